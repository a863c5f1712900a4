"""The FastAPI application factory. No globals: each call builds an app around the controller it is given."""

from __future__ import annotations

from fastapi import FastAPI

from service.api.contract import ControllerAPI, GeometryKinematics, KinematicsAPI
from service.api.errors import install_error_handlers
from service.api.routes import commands, state
from service.api.routes import kinematics as kinematics_routes

__all__ = ["create_app"]

_DESCRIPTION = """\
REST interface of the hexapod daemon (6-RSS rotary Stewart platform).

Units: lengths in millimetres, angles in degrees, durations in seconds, loop timings in microseconds.
Orientation is roll, pitch, yaw about the fixed base axes: R = Rz(yaw)·Ry(pitch)·Rx(roll).
Arms are numbered 0..5. With a token configured, every POST except /v1/kinematics/* needs
`Authorization: Bearer <token>`; GETs are open.
"""


def create_app(
    controller: ControllerAPI, *, token: str | None = None, kinematics: KinematicsAPI | None = None
) -> FastAPI:
    """Build the REST app for `controller`.

    Args:
        controller: the daemon's `service.controller.Controller` (anything with its interface).
        token: if non-empty, command POSTs need ``Authorization: Bearer <token>`` (401 otherwise).
        kinematics: what answers /v1/kinematics/*; by default solved here, on ``controller.geometry`` (the HTTP
            process passes its `RemoteController`, which asks the daemon).

    Returns:
        The FastAPI app; OpenAPI UI at /docs, schema at /openapi.json.
    """
    app = FastAPI(title="hexapod", version="1", description=_DESCRIPTION, docs_url="/docs")
    app.state.controller = controller
    app.state.kinematics = kinematics or GeometryKinematics(controller.geometry)
    app.state.token = token or None
    install_error_handlers(app)
    app.include_router(state.router)
    app.include_router(commands.router)
    app.include_router(kinematics_routes.router)
    return app
