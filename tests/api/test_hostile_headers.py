"""Oversized and unreadable request heads against the server as the daemon builds it (`build_server`: uvicorn with
`ClosingH11Protocol`), on 127.0.0.1, over raw sockets with bounded reads.

A 1 MB ``Authorization`` header used to get a TCP reset: h11 gave up past its 16 KiB buffer, uvicorn wrote a
plain-text 400 and closed with the rest of the request unread. Now the client reads a 431 in the error shape, for
a header section too large however it is made up and however it arrives, and the server serves on.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import socket
import time
from collections.abc import AsyncIterator
from typing import Any

import httpx
import pytest

from service.access import HttpAccess
from service.api.limits import MAX_HEADER_BYTES
from service.api.serving import bound_port, build_server, start_serving
from tests.api.conftest import AUTH, TOKEN, Daemon, Remote, remote  # noqa: F401 (remote: the fixture, used by name)

READ_TIMEOUT_S = 10.0
READ_MAX_BYTES = 1 << 20
MB = 1 << 20


async def _no_metrics() -> tuple[bytes, str]:
    return b"", "text/plain"


@contextlib.asynccontextmanager
async def _served(daemon: Daemon, access: HttpAccess | None = None) -> AsyncIterator[int]:
    """The daemon fixture's controller behind `build_server`, as the daemon serves it; yields the port."""
    server = build_server(daemon.controller, _no_metrics, host="127.0.0.1", port=0, access=access or HttpAccess())
    task = await start_serving(server)
    try:
        port = bound_port(server)
        assert port is not None
        yield port
    finally:
        server.should_exit = True
        async with asyncio.timeout(20):
            await task


def _exchange(port: int, request: bytes) -> bytes:
    """Send ``request`` whole on a fresh connection, then read until the server closes: at most `READ_MAX_BYTES`,
    for at most `READ_TIMEOUT_S`. A reset, on sending or reading, fails the test."""
    deadline = time.monotonic() + READ_TIMEOUT_S
    with socket.create_connection(("127.0.0.1", port), timeout=READ_TIMEOUT_S) as sock:
        try:
            sock.sendall(request)
            received = bytearray()
            while len(received) < READ_MAX_BYTES and time.monotonic() < deadline:
                chunk = sock.recv(65536)
                if not chunk:
                    break
                received += chunk
        except ConnectionResetError as exc:
            pytest.fail(f"the connection was reset instead of answered ({len(request)} bytes sent): {exc}")
    return bytes(received)


async def _ask(port: int, request: bytes) -> tuple[int, dict[str, str], Any]:
    """(status, headers, parsed body) of the one answer to ``request``."""
    raw = await asyncio.to_thread(_exchange, port, request)
    head, sep, body = raw.partition(b"\r\n\r\n")
    assert sep, f"no complete answer: {raw[:200]!r}"
    status_line, *lines = head.decode("latin-1").split("\r\n")
    headers = {name.strip().lower(): value.strip() for name, _, value in (line.partition(":") for line in lines)}
    assert len(body) == int(headers["content-length"]), (headers, body[:200])
    return int(status_line.split()[1]), headers, json.loads(body) if body else None


def _get(path: str = "/healthz", *extra: str) -> bytes:
    return "\r\n".join([f"GET {path} HTTP/1.1", "Host: 127.0.0.1", *extra, "", ""]).encode()


def _assert_431(status: int, headers: dict[str, str], body: Any) -> None:
    assert status == 431, body
    assert headers["content-type"] == "application/json" and headers["connection"] == "close", headers
    assert body["detail"]["error"] == "headers_too_large", body
    assert body["detail"]["limit"] == MAX_HEADER_BYTES and str(MAX_HEADER_BYTES) in body["detail"]["message"], body


async def test_a_1mb_authorization_header_is_answered_431_not_reset(daemon: Daemon) -> None:
    async with _served(daemon, HttpAccess(command_token=TOKEN)) as port:
        started = time.monotonic()
        _assert_431(*await _ask(port, _get("/v1/state", "Authorization: Bearer " + "a" * MB)))
        assert time.monotonic() - started < READ_TIMEOUT_S / 2
        # The server serves on, the next client as any other.
        status, _, body = await _ask(port, _get("/v1/state", f"Authorization: Bearer {TOKEN}", "Connection: close"))
        assert status == 200 and body["mode"] == "disabled", body


@pytest.mark.parametrize("request_bytes", [
    _get("/healthz", *(f"X-Pad-{i}: {'p' * 40}" for i in range(20_000))),  # many small headers, ~1 MB
    _get("/healthz?q=" + "q" * MB),  # a request line of 1 MB
    _get("/healthz", "X-Pad: " + "p" * (MAX_HEADER_BYTES + 1)),  # just past the bound, sent in one piece
    _get("/healthz", *(f"X-Pad-{i}: {'p' * 100}" for i in range(200))),  # 22 KB of headers, in one piece
    # A body after the oversized head: it is read and dropped too.
    b"POST /v1/enable HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nContent-Length: 65536\r\n"
    + b"X-Pad: " + b"p" * (2 * MAX_HEADER_BYTES) + b"\r\n\r\n" + b" " * 65536,
], ids=["many headers", "long request line", "just past the bound", "whole 22 KB", "with a body"])
async def test_every_oversized_header_section_is_answered_431(daemon: Daemon, request_bytes: bytes) -> None:
    async with _served(daemon) as port:
        _assert_431(*await _ask(port, request_bytes))
        status, _, body = await _ask(port, _get("/healthz", "Connection: close"))
        assert status == 200, body
    assert (await daemon.client.get("/v1/state")).json()["mode"] == "disabled", "the enable never reached the core"


async def test_a_header_section_within_the_bound_is_served(daemon: Daemon) -> None:
    pad = "p" * (MAX_HEADER_BYTES - 200)  # the rest of the request line and headers fits in 200 bytes
    async with _served(daemon) as port:
        status, _, body = await _ask(port, _get("/healthz", f"X-Pad: {pad}", "Connection: close"))
        assert status == 200 and body["status"] == "ok", body


@pytest.mark.parametrize("request_bytes", [
    b"NOT A REQUEST\r\n\r\n",
    b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: twelve\r\n\r\n",
    b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nBad Header Name: x\r\n\r\n",
], ids=["request line", "content length", "header name"])
async def test_an_unreadable_request_is_400_bad_request_in_the_shape(daemon: Daemon, request_bytes: bytes) -> None:
    async with _served(daemon) as port:
        status, headers, body = await _ask(port, request_bytes)
        assert status == 400 and headers["content-type"] == "application/json", body
        assert body["detail"]["error"] == "bad_request", body
        assert body["detail"]["message"].startswith("not an HTTP/1.1 request this server can read"), body


async def test_an_http_client_sees_the_431_too(daemon: Daemon) -> None:
    # httpx writes the whole request before it reads, as most clients do: it is what the reset used to hit.
    async with _served(daemon) as port, httpx.AsyncClient(timeout=READ_TIMEOUT_S) as client:
        r = await client.get(f"http://127.0.0.1:{port}/healthz", headers={"Authorization": "Bearer " + "b" * MB})
        assert r.status_code == 431 and r.json()["detail"]["error"] == "headers_too_large", r.text


async def test_the_http_process_answers_431(remote: Remote) -> None:  # noqa: F811
    # Where the issue saw it: the daemon's own HTTP process, which builds its server with the same build_server.
    r = await remote.client.get("/v1/state", headers={**AUTH, "X-Pad": "p" * MB})
    assert r.status_code == 431 and r.json()["detail"]["error"] == "headers_too_large", r.text
    assert (await remote.client.get("/v1/state", headers=AUTH)).status_code == 200
