"""The limits a request meets before its JSON is parsed: body size (413), nesting depth and item count (422), and the
bound on solves in flight, against a real uvicorn; and the byte scan that measures a body's structure."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import AsyncIterator
from typing import Any

import httpx
import pytest
from hypothesis import given
from hypothesis import strategies as st

from service.api.limits import DEFAULT_MAX_BODY_BYTES, MAX_DEPTH, MAX_ITEMS, json_structure
from tests.api.conftest import AUTH, Daemon, Remote, remote  # noqa: F401 (remote: the fixture, used by name)

# "Well under a second" for a refusal that reads none of the body (the figure before: 6-12 s).
_REFUSED_WITHIN_S = 1.0
_TEN_MB = 10 * 1024 * 1024


def _detail(response: httpx.Response) -> dict[str, Any]:
    body = response.json()
    assert set(body) == {"detail"} and isinstance(body["detail"], dict), body
    detail: dict[str, Any] = body["detail"]
    assert isinstance(detail["error"], str) and isinstance(detail["message"], str), detail
    return detail


async def _reads_while(daemon: Daemon, busy: asyncio.Task[httpx.Response]) -> list[int]:
    """Another client's GET /v1/state, over and over until `busy` is done (at most 200 times): their statuses."""
    statuses = []
    async with httpx.AsyncClient(base_url=daemon.url, timeout=20.0) as other:
        for _ in range(200):
            statuses.append((await other.get("/v1/state")).status_code)
            if busy.done():
                break
    return statuses


async def test_a_10mb_body_is_refused_unread_while_another_client_is_answered(daemon: Daemon) -> None:
    body = b"[" + b"0," * (_TEN_MB // 2) + b"0]"
    started = time.perf_counter()
    post = asyncio.create_task(daemon.client.post(
        "/v1/kinematics/forward", content=body, headers={"Content-Type": "application/json"}))
    statuses = await _reads_while(daemon, post)
    r = await post
    elapsed = time.perf_counter() - started
    assert r.status_code == 413, r.text
    detail = _detail(r)
    assert detail["error"] == "too_large" and detail["limit"] == DEFAULT_MAX_BODY_BYTES
    assert str(DEFAULT_MAX_BODY_BYTES) in detail["message"]
    assert elapsed < _REFUSED_WITHIN_S, f"refused after {elapsed:.2f} s"
    assert statuses and all(s == 200 for s in statuses), statuses


def _stream(total: int, counter: list[int]) -> AsyncIterator[bytes]:
    async def chunks() -> AsyncIterator[bytes]:
        yield b"["
        for _ in range(total // 65536):  # bounded, whether or not the server stops reading
            counter[0] += 65536
            yield b"0," * 32768

    return chunks()


async def test_the_http_process_refuses_a_10mb_body_while_serving_state(remote: Remote) -> None:  # noqa: F811
    # Where the issue saw it: the daemon's own HTTP process, which once missed its ping check while parsing.
    body = b"[" + b"0," * (_TEN_MB // 2) + b"0]"
    started = time.perf_counter()
    post = asyncio.create_task(remote.client.post(
        "/v1/kinematics/forward", content=body, headers={**AUTH, "Content-Type": "application/json"}))
    statuses = []
    for _ in range(200):
        statuses.append((await remote.client.get("/v1/state", headers=AUTH)).status_code)
        if post.done():
            break
    r = await post
    assert time.perf_counter() - started < _REFUSED_WITHIN_S
    assert r.status_code == 413 and _detail(r)["error"] == "too_large", r.text
    assert all(s == 200 for s in statuses), statuses


async def test_a_streamed_body_without_a_length_is_refused_once_it_passes_the_limit(daemon: Daemon) -> None:
    sent = [0]
    started = time.perf_counter()
    r = await daemon.client.post("/v1/goal", content=_stream(_TEN_MB, sent),
                                 headers={"Content-Type": "application/json"})
    assert time.perf_counter() - started < _REFUSED_WITHIN_S
    assert r.status_code == 413 and _detail(r)["error"] == "too_large", r.text
    assert (await daemon.client.get("/v1/state")).status_code == 200


async def test_an_endless_body_is_cut_off(daemon: Daemon) -> None:
    # The server reads a refused body on (so that the client sees the 413) only so far: then it hangs up.
    sent, limit = [0], 256 * 1024 * 1024
    try:
        r = await daemon.client.post("/v1/goal", content=_stream(limit, sent),
                                     headers={"Content-Type": "application/json"})
        assert r.status_code == 413, r.text
    except httpx.TransportError:
        pass  # hung up while we were still writing: the other way to be cut off
    assert sent[0] < limit // 2, f"the server read {sent[0]} bytes of a refused body"
    assert (await daemon.client.get("/v1/state")).status_code == 200


@pytest.mark.parametrize("path", ["/v1/goal", "/v1/enable", "/v1/kinematics/inverse", "/v1/state", "/healthz"])
async def test_every_route_refuses_a_body_over_the_limit_with_413(daemon: Daemon, path: str) -> None:
    body = b'{"pad": "' + b"x" * DEFAULT_MAX_BODY_BYTES + b'"}'
    r = await daemon.client.request(
        "GET" if path in ("/v1/state", "/healthz") else "POST", path, content=body,
        headers={"Content-Type": "application/json"},
    )
    assert r.status_code == 413, r.text
    assert _detail(r)["error"] == "too_large"


async def test_a_body_just_under_the_limit_is_parsed(daemon: Daemon) -> None:
    # Whitespace is valid JSON padding: the body is read and parsed, and refused only for what it says.
    pose = {"x": 0, "y": 0, "z": 150, "roll": 0, "pitch": 0, "yaw": 0}
    text = json.dumps({"pose": pose}).encode()
    body = text[:-1] + b" " * (DEFAULT_MAX_BODY_BYTES - len(text)) + b"}"
    assert len(body) == DEFAULT_MAX_BODY_BYTES
    r = await daemon.client.post("/v1/kinematics/inverse", content=body, headers={"Content-Type": "application/json"})
    assert r.status_code == 200, r.text


async def test_an_object_of_100000_keys_is_refused_unparsed(daemon: Daemon) -> None:
    body = json.dumps({f"k{i}": 0 for i in range(100_000)}).encode()
    started = time.perf_counter()
    r = await daemon.client.post("/v1/goal", content=body, headers={"Content-Type": "application/json"})
    assert time.perf_counter() - started < _REFUSED_WITHIN_S
    assert r.status_code == 413 and _detail(r)["error"] == "too_large", r.text


async def test_more_items_than_allowed_are_refused_naming_the_limit(daemon: Daemon) -> None:
    many = {"drive_angles": [0.0] * (MAX_ITEMS + 1)}
    r = await daemon.client.post("/v1/kinematics/forward", json=many)
    assert r.status_code == 422, r.text
    detail = _detail(r)
    assert detail["error"] == "too_many_items" and detail["limit"] == MAX_ITEMS
    keys = {f"k{i}": 0 for i in range(MAX_ITEMS + 1)}
    r = await daemon.client.post("/v1/kinematics/forward", json=keys)
    assert r.status_code == 422 and _detail(r)["error"] == "too_many_items", r.text


@pytest.mark.parametrize("depth", [MAX_DEPTH + 1, 20_000])
async def test_deep_nesting_is_refused_before_the_parser_recurses(daemon: Daemon, depth: int) -> None:
    for opening, closing in ((b"[", b"]"), (b'{"a":', b"}")):
        body = opening * depth + b"0" + closing * depth
        r = await daemon.client.post("/v1/goal", content=body, headers={"Content-Type": "application/json"})
        assert r.status_code in (413, 422), r.text  # 20 000 objects deep is past the size limit too
        detail = _detail(r)
        if r.status_code == 422:
            assert detail["error"] == "too_deep" and detail["limit"] == MAX_DEPTH
    assert (await daemon.client.get("/healthz")).status_code == 200


async def test_nesting_at_the_limit_reaches_the_schema(daemon: Daemon) -> None:
    body = b"[" * MAX_DEPTH + b"]" * MAX_DEPTH
    r = await daemon.client.post("/v1/goal", content=body, headers={"Content-Type": "application/json"})
    assert r.status_code == 422 and _detail(r)["error"] == "invalid_request", r.text


@pytest.mark.parametrize("body", [
    b'"\\' * 20_000,  # escaped quotes without end: a scan that restarts at each quote is quadratic (7 s)
    b'["' + b"\\" * 30_000 + b'"]',
    b"[" * 30_000,
    b"," * 60_000,
])
async def test_a_body_made_to_slow_the_scan_is_answered_at_once(daemon: Daemon, body: bytes) -> None:
    started = time.perf_counter()
    r = await daemon.client.post("/v1/goal", content=body, headers={"Content-Type": "application/json"})
    assert time.perf_counter() - started < _REFUSED_WITHIN_S
    assert r.status_code == 422, r.text


async def test_a_flood_of_solves_is_answered_and_state_reads_go_on(daemon: Daemon) -> None:
    home = (await daemon.client.get("/v1/geometry")).json()["home"]
    limits = httpx.Limits(max_connections=40)
    async with httpx.AsyncClient(base_url=daemon.url, timeout=30.0, limits=limits) as flood:
        posts = [asyncio.create_task(flood.post("/v1/kinematics/inverse", json={"pose": home})) for _ in range(40)]
        gathered = asyncio.gather(*posts)
        statuses = await _reads_while(daemon, asyncio.ensure_future(gathered))
        answers = await gathered
    # Each solve is answered, or refused busy in the one error shape; none fails.
    assert all(r.status_code == 200 or (r.status_code == 503 and _detail(r)["error"] == "busy") for r in answers)
    assert any(r.status_code == 200 for r in answers)
    assert all(s == 200 for s in statuses), statuses


# The reference: the structure of a parsed value, walked.
def _walk(value: Any, depth: int = 0) -> tuple[int, int]:
    if isinstance(value, dict | list):
        children = value.values() if isinstance(value, dict) else value
        deepest, most = depth + 1, len(value) or 1  # the scan counts an empty container as one item
        for child in children:
            d, m = _walk(child, depth + 1)
            deepest, most = max(deepest, d), max(most, m)
        return deepest, most
    return depth, 0


_JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(alphabet=st.sampled_from('ab[]{},:"\\\n é')),
    lambda children: st.lists(children, max_size=5)
    | st.dictionaries(st.text(alphabet=st.sampled_from('k[]{},"\\'), max_size=4), children, max_size=5),
    max_leaves=30,
)


@given(_JSON, st.booleans())
def test_the_scan_measures_what_the_parser_would_build(value: Any, indent: bool) -> None:
    text = json.dumps(value, indent=2 if indent else None, ensure_ascii=False).encode()
    assert json_structure(text) == _walk(value)
