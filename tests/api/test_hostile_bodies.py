"""Bodies that Python's JSON decoder takes or fails on in its own way, refused as one strict JSON text: a key named
twice (at any depth, the last one used to win), a UTF-8 byte-order mark, invalid UTF-8, an integer too long to read.

End to end against a real uvicorn (the daemon fixture: simulator, controller, app); the scan itself, `json_errors`,
is property-tested on its own: valid JSON is never refused, and a repeated key is named where it is.
"""

from __future__ import annotations

import json
from typing import Any

import httpx
import pytest
from hypothesis import given
from hypothesis import strategies as st

from service.api.limits import json_errors
from tests.api.conftest import Daemon
from tests.api.rest_helpers import enable, home

JSON = {"Content-Type": "application/json"}
BOM = b"\xef\xbb\xbf"


def _detail(r: httpx.Response) -> dict[str, Any]:
    body = r.json()
    assert list(body) == ["detail"], body
    detail: dict[str, Any] = body["detail"]
    assert isinstance(detail["error"], str) and isinstance(detail["message"], str), detail
    return detail


def _pose_text(pose: dict[str, float], *, again: tuple[str, float] | None = None) -> str:
    """The pose as JSON text, with ``again`` = (key, value) named a second time after the others."""
    members = [f'"{k}": {v!r}' for k, v in pose.items()]
    if again is not None:
        members.append(f'"{again[0]}": {again[1]!r}')
    return "{" + ", ".join(members) + "}"


async def _post(daemon: Daemon, path: str, body: bytes) -> httpx.Response:
    return await daemon.client.post(path, content=body, headers=JSON)


async def test_a_repeated_key_in_a_goal_is_refused_naming_it_and_nothing_moves(daemon: Daemon) -> None:
    await enable(daemon.client)
    pose = await home(daemon.client)
    # The last x used to win: this goal was solved as x = home + 10 and answered 202.
    body = '{"pose": ' + _pose_text(pose, again=("x", pose["x"] + 10)) + "}"
    r = await _post(daemon, "/v1/goal", body.encode())
    assert r.status_code == 422, r.text
    detail = _detail(r)
    assert detail["error"] == "invalid_request"
    assert detail["errors"] == [{"loc": ["body", "pose", "x"], "msg": "duplicate key 'x': an object may name each "
                                 "key once", "type": "json_duplicate_key", "ctx": {"key": "x"}}]
    assert detail["message"].startswith("pose.x: duplicate key 'x'"), detail["message"]
    state = (await daemon.client.get("/v1/state")).json()
    assert state["goal"] is None and state["mode"] == "enabled", state
    assert (await daemon.client.post("/v1/disable")).status_code == 200


async def test_two_pose_keys_are_refused_at_the_top(daemon: Daemon) -> None:
    await enable(daemon.client)
    pose = await home(daemon.client)
    body = '{"pose": ' + _pose_text(pose) + ', "pose": ' + _pose_text({**pose, "z": pose["z"] + 5}) + "}"
    r = await _post(daemon, "/v1/goal", body.encode())
    assert r.status_code == 422, r.text
    assert [e["loc"] for e in _detail(r)["errors"]] == [["body", "pose"]]
    assert (await daemon.client.get("/v1/state")).json()["goal"] is None
    assert (await daemon.client.post("/v1/disable")).status_code == 200


@pytest.mark.parametrize(("path", "body", "loc"), [
    ("/v1/kinematics/forward", b'{"drive_angles": [0, 0, 0, 0, 0, 0], "seed": {"yaw": 0, "yaw": 1}}',
     ["body", "seed", "yaw"]),
    ("/v1/kinematics/inverse", b'{"pose": {"x": 0, "y": 0, "z": 160, "roll": 0, "pitch": 0, "yaw": 0, "y": 3}}',
     ["body", "pose", "y"]),
    ("/v1/goal", b'[{"a": [1, {"b": 2, "b": 3}]}]', ["body", 0, "a", 1, "b"]),
    # A command that takes no body: a body it is sent must still be one JSON text, as the depth limit holds there.
    ("/v1/enable", b'{"a": 1, "a": 2}', ["body", "a"]),
])
async def test_a_repeated_key_at_any_depth_of_any_route_is_named(
    daemon: Daemon, path: str, body: bytes, loc: list[Any]
) -> None:
    r = await _post(daemon, path, body)
    assert r.status_code == 422, r.text
    detail = _detail(r)
    assert detail["error"] == "invalid_request" and [e["loc"] for e in detail["errors"]] == [loc], detail
    assert (await daemon.client.get("/v1/state")).json()["mode"] == "disabled", "the enable did not happen"


async def test_a_byte_order_mark_is_refused_saying_it_is_not_json(daemon: Daemon) -> None:
    pose = await home(daemon.client)
    r = await _post(daemon, "/v1/kinematics/inverse", BOM + json.dumps({"pose": pose}).encode())
    assert r.status_code == 422, r.text
    detail = _detail(r)
    assert detail["error"] == "invalid_request"
    assert "byte-order mark" in detail["message"] and "RFC 8259" in detail["message"], detail["message"]
    assert [(e["loc"], e["type"]) for e in detail["errors"]] == [(["body", 0], "json_invalid")]
    # Without it, the same body is solved.
    assert (await _post(daemon, "/v1/kinematics/inverse", json.dumps({"pose": pose}).encode())).status_code == 200


# Each answered 400 bad_request before, a code docs/api.md did not list; `{` and `[1,` were 422 json_invalid.
MALFORMED = {
    "truncated object": b"{",
    "truncated array": b"[1,",
    "byte-order mark": BOM + b'{"pose": {}}',
    "5000-digit integer": b'{"pose": {"x": ' + b"1" * 5000 + b"}}",
    "negative 5000-digit integer": b'{"drive_angles": [-' + b"9" * 5000 + b", 0, 0, 0, 0, 0]}",
    "invalid UTF-8 in a string": b'{"pose": {"x": "\xff"}}',
    "a lone continuation byte": b'{"pose": \x80}',
    "UTF-16 with its mark": "{}".encode("utf-16"),
}


@pytest.mark.parametrize("body", MALFORMED.values(), ids=MALFORMED.keys())
async def test_every_malformed_body_is_answered_as_malformed_json_is(daemon: Daemon, body: bytes) -> None:
    for path in ("/v1/goal", "/v1/kinematics/forward"):
        r = await _post(daemon, path, body)
        assert r.status_code == 422, (path, r.text)
        detail = _detail(r)
        assert detail["error"] == "invalid_request", detail
        (error,) = detail["errors"]
        assert error["type"] == "json_invalid" and error["msg"] == "JSON decode error", error
        assert error["loc"][0] == "body" and isinstance(error["loc"][1], int), error
        assert detail["message"].startswith("body: not JSON at character "), detail["message"]
        assert "1111111111" not in r.text, "the input is not echoed"


async def test_a_long_integer_names_its_length_and_a_long_float_still_reaches_the_schema(daemon: Daemon) -> None:
    r = await _post(daemon, "/v1/goal", MALFORMED["5000-digit integer"])
    assert "an integer of 5000 digits" in _detail(r)["message"], r.text
    assert _detail(r)["errors"][0]["loc"] == ["body", 15]
    # A float that long is JSON Python reads (as infinity): the schema refuses it, naming the field.
    r = await _post(daemon, "/v1/goal", b'{"pose": {"x": 1' + b"0" * 5000 + b'.5}}')
    assert r.status_code == 422 and "pose.x" in _detail(r)["message"], r.text


# ---- json_errors on its own -------------------------------------------------------------------------------------

_scalars = st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False, allow_infinity=False) | st.text()
_values = st.recursive(
    _scalars, lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=5), inner, max_size=5),
    max_leaves=20,
)


@given(value=_values, ascii_only=st.booleans(), indent=st.none() | st.integers(0, 3))
def test_json_that_names_each_key_once_is_never_refused(value: Any, ascii_only: bool, indent: int | None) -> None:
    assert json_errors(json.dumps(value, ensure_ascii=ascii_only, indent=indent).encode()) == []


def _objects(value: Any, path: tuple[Any, ...] = ()) -> list[tuple[tuple[Any, ...], dict[str, Any]]]:
    """Every non-empty object of ``value`` with its path."""
    found = []
    if isinstance(value, dict):
        if value:
            found.append((path, value))
        for key, child in value.items():
            found += _objects(child, (*path, key))
    elif isinstance(value, list):
        for index, child in enumerate(value):
            found += _objects(child, (*path, index))
    return found


def _dumps(value: Any, twice: tuple[Any, ...], path: tuple[Any, ...] = ()) -> str:
    """``value`` as JSON, the object at ``twice`` naming its first key a second time at its end."""
    if isinstance(value, dict):
        members = [f"{json.dumps(k)}: {_dumps(v, twice, (*path, k))}" for k, v in value.items()]
        if path == twice:
            first = next(iter(value))
            members.append(f"{json.dumps(first)}: {_dumps(value[first], (), (None,))}")
        return "{" + ", ".join(members) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(_dumps(v, twice, (*path, i)) for i, v in enumerate(value)) + "]"
    return json.dumps(value)


@given(value=_values.filter(lambda v: bool(_objects(v))), data=st.data())
def test_a_key_named_twice_is_found_where_it_is(value: Any, data: st.DataObject) -> None:
    path, obj = data.draw(st.sampled_from(_objects(value)))
    key = next(iter(obj))
    errors = json_errors(_dumps(value, path).encode())
    assert [(e["loc"], e["type"], e["ctx"]) for e in errors] == [(["body", *path, key], "json_duplicate_key",
                                                                  {"key": key})]


def test_at_most_ten_repeats_are_listed() -> None:
    body = ("[" + ", ".join(['{"a": 1, "a": 2}'] * 60) + "]").encode()
    errors = json_errors(body)
    assert [e["loc"] for e in errors] == [["body", i, "a"] for i in range(10)]


def test_an_integer_inside_a_string_is_not_the_long_one() -> None:
    digits = b"7" * 5000
    (error,) = json_errors(b'{"s": "' + digits + b'", "n": ' + digits + b"}")
    assert error["loc"] == ["body", 5015] and "5000 digits" in error["ctx"]["error"], error
