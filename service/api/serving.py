"""The REST app in uvicorn, as the daemon serves it: in its HTTP process, or inline on the daemon's own loop."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Generator
from typing import TYPE_CHECKING

import uvicorn
from fastapi import Depends, FastAPI, Response

from service.access import HttpAccess
from service.api.app import create_app
from service.api.contract import MetricsRender, RestAPI
from service.api.deps import require_observe

if TYPE_CHECKING:
    from service.daemon.local import CoreAPI

__all__ = ["MetricsRender", "QuietServer", "add_metrics_route", "bound_port", "build_server", "start_serving"]


class QuietServer(uvicorn.Server):
    """uvicorn without its signal handlers: the daemon owns signals and decides the shutdown order."""

    @contextlib.contextmanager
    def capture_signals(self) -> Generator[None, None, None]:
        yield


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
        The server, not started (`start_serving`).
    """
    app = create_app(controller, access=access)
    add_metrics_route(app, render_metrics)
    return QuietServer(uvicorn.Config(app, host=host, port=port, log_config=None, access_log=False, lifespan="off"))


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
