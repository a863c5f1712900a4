"""The REST app in uvicorn, as the daemon serves it: in its HTTP process, or inline on the daemon's own loop.

uvicorn speaks HTTP/1.1 with h11 here, always (`ClosingH11Protocol`): its "auto" choice would take httptools
whenever it is installed, whose parser buffers a header section of any size. h11 buffers at most
`MAX_HEADER_BYTES` of an incomplete one; beyond that, and for a request it cannot parse, uvicorn would answer a
plain-text 400 and close at once, and a client still sending (a 1 MB header) would read a TCP reset, not the
answer. `ClosingH11Protocol` answers in the API's error shape (431 ``headers_too_large``, 400 ``bad_request``) and
reads what the client still sends before it closes; `HeaderLimits` refuses a header section that arrived whole.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import Generator
from typing import TYPE_CHECKING, Any

import h11
import uvicorn
from fastapi import Depends, FastAPI, Response
from uvicorn.protocols.http.h11_impl import H11Protocol

from service.access import HttpAccess
from service.api.app import create_app
from service.api.contract import MetricsRender, RestAPI
from service.api.deps import require_observe
from service.api.errors import error_body
from service.api.limits import DRAIN_MAX_BYTES, DRAIN_S, MAX_HEADER_BYTES, HeaderLimits

if TYPE_CHECKING:
    from service.daemon.local import CoreAPI

__all__ = [
    "ClosingH11Protocol",
    "MetricsRender",
    "QuietServer",
    "add_metrics_route",
    "bound_port",
    "build_server",
    "start_serving",
]


class QuietServer(uvicorn.Server):
    """uvicorn without its signal handlers: the daemon owns signals and decides the shutdown order."""

    @contextlib.contextmanager
    def capture_signals(self) -> Generator[None, None, None]:
        yield


class _Connection(h11.Connection):
    """h11's connection, keeping the protocol error it raised: uvicorn's handler is told only that there was one."""

    refused: h11.RemoteProtocolError | None = None

    def next_event(self) -> Any:
        try:
            return super().next_event()
        except h11.RemoteProtocolError as exc:
            self.refused = exc
            raise


class ClosingH11Protocol(H11Protocol):
    """uvicorn's h11 protocol, refusing a request h11 cannot take in the error shape, so that the client reads it.

    h11 suggests the status (`h11.RemoteProtocolError.error_status_hint`): 431 ``headers_too_large`` for a request
    line and headers beyond its buffer bound, else 400 ``bad_request`` with its reason. After the answer the
    connection is shut for writing and what the client still sends is read and dropped, up to `DRAIN_MAX_BYTES`
    or `DRAIN_S`, until it closes its side: closing with its bytes unread would reset the connection, and most
    clients write their whole request before they read, so they would see the reset and not the answer.
    """

    def __init__(self, config: uvicorn.Config, *args: Any, **kwargs: Any) -> None:
        super().__init__(config, *args, **kwargs)
        self.max_header_bytes = config.h11_max_incomplete_event_size or MAX_HEADER_BYTES
        self.conn = self._connection = _Connection(h11.SERVER, self.max_header_bytes)
        self._dropped: int | None = None  # bytes read and dropped after a refusal; None until one
        self._closer: asyncio.TimerHandle | None = None

    def data_received(self, data: bytes) -> None:
        if self._dropped is None:
            super().data_received(data)
            return
        self._dropped += len(data)
        if self._dropped > DRAIN_MAX_BYTES:
            self.transport.close()

    def send_400_response(self, msg: str) -> None:
        # uvicorn's name: called for every request h11 refused, with a fixed text; the cause is on the connection.
        if self.cycle is not None and not self.cycle.response_complete:
            # A request's body broke off while the app had it: no answer of ours can follow on this connection.
            self.transport.close()
            return
        refused = self._connection.refused
        if refused is not None and refused.error_status_hint == 431:
            status = 431
            body = error_body("headers_too_large", f"the request line and headers are larger than "
                              f"{self.max_header_bytes} bytes", limit=self.max_header_bytes)
        else:
            status = 400
            body = error_body("bad_request", f"not an HTTP/1.1 request this server can read: {refused or msg}")
        content = json.dumps(body).encode()
        headers = [(b"content-type", b"application/json"), (b"content-length", str(len(content)).encode()),
                   (b"connection", b"close")]
        try:
            for event in (h11.Response(status_code=status, headers=headers), h11.Data(data=content),
                          h11.EndOfMessage()):
                self.transport.write(self.conn.send(event) or b"")
        except h11.LocalProtocolError:  # a response was under way already: nothing more can be said
            self.transport.close()
            return
        self._dropped = 0
        if self.transport.can_write_eof():
            self.transport.write_eof()  # the answer is complete; the client's EOF then closes (eof_received)
        self._closer = self.loop.call_later(DRAIN_S, self.transport.close)

    def connection_lost(self, exc: Exception | None) -> None:
        if self._closer is not None:
            self._closer.cancel()
        super().connection_lost(exc)


def add_metrics_route(app: FastAPI, render: MetricsRender) -> None:
    """Add `GET /metrics` (Prometheus text format) to `app`; with tokens configured, it needs the observe one.

    `render` returns what `service.metrics.Metrics.render` does: awaited, because in the HTTP process the
    registry is in the daemon (a call over the channel); in one process, `Metrics.render_async`.
    """

    async def get_metrics() -> Response:
        body, content_type = await render()
        return Response(content=body, media_type=content_type)

    access: HttpAccess | None = getattr(app.state, "access", None)  # None: an app not made by create_app
    guarded = access is not None and access.authenticated
    app.add_api_route("/metrics", get_metrics, methods=["GET"], include_in_schema=False,
                      dependencies=[Depends(require_observe)] if guarded else None)


def build_server(
    controller: RestAPI | CoreAPI, render_metrics: MetricsRender, *, host: str, port: int, access: HttpAccess
) -> QuietServer:
    """The REST app around `controller`, with GET /metrics, in uvicorn as the daemon runs it (in the HTTP process,
    around its `RemoteController`, or inline on its own loop, around the `Controller`: see `create_app`).

    Args:
        controller: what the routes call (see `create_app`).
        render_metrics: the Prometheus page, for GET /metrics.
        host: the address to listen on.
        port: the port (0: the OS's choice; `bound_port` tells which).
        access: tokens, Host allow-list, CORS origins and body limit (`service.access.resolve_access`).

    Returns:
        The server, not started (`start_serving`): HTTP/1.1 by `ClosingH11Protocol`, request line and headers
        within `MAX_HEADER_BYTES`, no WebSocket (the API has none: an upgrade request is an ordinary request).
    """
    app = create_app(controller, access=access)
    add_metrics_route(app, render_metrics)
    config = uvicorn.Config(
        HeaderLimits(app, max_bytes=MAX_HEADER_BYTES), host=host, port=port, log_config=None, access_log=False,
        lifespan="off", http=ClosingH11Protocol, ws="none", h11_max_incomplete_event_size=MAX_HEADER_BYTES,
    )
    return QuietServer(config)


async def start_serving(server: QuietServer) -> asyncio.Task[None]:
    """Run `server` in a task and return the task once the server listens.

    Raises:
        OSError: it could not listen, naming the address (uvicorn logs the cause, such as the address in use).
    """
    where = f"{server.config.host}:{server.config.port}"

    async def serve() -> None:
        try:
            await server.serve()
        except SystemExit:
            # uvicorn exits when it cannot bind; a SystemExit out of a task would end the event loop at once,
            # skipping the clean stop. Make it an ordinary start-up error.
            raise OSError(f"HTTP server could not listen on {where}") from None

    task = asyncio.create_task(serve(), name="http")
    while not server.started:
        if task.done():
            task.result()  # re-raises why uvicorn could not start
            raise OSError(f"HTTP server could not listen on {where}: uvicorn stopped during start-up")
        await asyncio.sleep(0.01)
    return task


def bound_port(server: uvicorn.Server) -> int | None:
    """The port `server` listens on (the OS's choice with port 0), or None before it listens."""
    if not server.started:
        return None
    for srv in server.servers:
        for sock in srv.sockets:
            return int(sock.getsockname()[1])
    return None
