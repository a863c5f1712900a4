"""The FastAPI application factory. No globals: each call builds an app around the controller it is given."""

from __future__ import annotations

from typing import TYPE_CHECKING

from fastapi import FastAPI

from service.api.contract import RestAPI
from service.api.errors import install_error_handlers
from service.api.routes import commands, state
from service.api.routes import kinematics as kinematics_routes

if TYPE_CHECKING:
    from service.api.local import CoreAPI

__all__ = ["create_app"]

_DESCRIPTION = """\
REST interface of the hexapod daemon (6-RSS rotary Stewart platform).

Units: lengths in millimetres, angles in degrees, durations in seconds, loop timings in microseconds.
Orientation is roll, pitch, yaw about the fixed base axes: R = Rz(yaw)·Ry(pitch)·Rx(roll).
Arms are numbered 0..5. With a token configured, every POST except /v1/kinematics/* needs
`Authorization: Bearer <token>`; GETs are open.
"""


def create_app(controller: RestAPI | CoreAPI, *, token: str | None = None) -> FastAPI:
    """Build the REST app for `controller`.

    Args:
        controller: what the routes call, in plain data (`RestAPI`: the HTTP process's `RemoteController`), or
            the daemon's `service.controller.Controller` itself (anything with `CoreAPI`), which the app then
            reaches through `service.api.local.LocalAPI`, in this process, kinematics solved on its geometry.
        token: if non-empty, command POSTs need ``Authorization: Bearer <token>`` (401 otherwise).

    Returns:
        The FastAPI app; OpenAPI UI at /docs, schema at /openapi.json.
    """
    if isinstance(controller, RestAPI):
        api: RestAPI = controller
    else:
        # Here, not at the top: it imports numpy and the kinematics, which the HTTP process does without.
        from service.api.local import LocalAPI

        api = LocalAPI(controller)
    app = FastAPI(title="hexapod", version="1", description=_DESCRIPTION, docs_url="/docs")
    app.state.api = api
    app.state.token = token or None
    install_error_handlers(app)
    app.include_router(state.router)
    app.include_router(commands.router)
    app.include_router(kinematics_routes.router)
    return app
