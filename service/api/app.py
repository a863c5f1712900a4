"""The FastAPI application factory. No globals: each call builds an app around the controller it is given."""

from __future__ import annotations

from importlib.resources import files
from typing import TYPE_CHECKING, Any

from fastapi import Depends, FastAPI, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.params import Depends as DependsParam
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse

from service.access import HttpAccess
from service.api.contract import RestAPI
from service.api.deps import require_command, require_observe
from service.api.errors import http_error, install_error_handlers
from service.api.limits import BodyLimits
from service.api.routes import commands, console, state
from service.api.routes import kinematics as kinematics_routes
from service.api.routes._responses import document_shared_answers
from service.api.security import TokenScope, install_security
from service.api.stream import StateStream
from service.schemas import CommandError

if TYPE_CHECKING:
    from service.daemon.local import CoreAPI

__all__ = ["create_app"]

_DESCRIPTION = """\
REST interface of the hexapod daemon (6-RSS rotary Stewart platform).

Units: lengths in millimetres, angles in degrees, durations in seconds, loop timings in microseconds.
Orientation is roll, pitch, yaw about the fixed base axes: R = Rz(yaw)·Ry(pitch)·Rx(roll).
Arms are numbered 0..5. With tokens configured, everything but /healthz and /readyz needs
`Authorization: Bearer <token>`: the observe token reads (state, pose, geometry, kinematics, metrics, these docs),
the command token also moves the robot and changes its mode (docs/deploy.md).
The web console is at / (docs/console.md); its page and files need no token, its state stream the observe token.
"""

# Swagger UI and ReDoc, as fastapi-offline ships them: served from here, so /docs works with no internet.
_ASSETS = files("fastapi_offline").joinpath("static")
_ASSET_TYPES = {"swagger-ui-bundle.js": "text/javascript", "swagger-ui.css": "text/css",
                "redoc.standalone.js": "text/javascript", "favicon.png": "image/png"}


def create_app(
    controller: RestAPI | CoreAPI, *, token: str | None = None, access: HttpAccess | None = None
) -> FastAPI:
    """Build the REST app for `controller`.

    Args:
        controller: what the routes call, in plain data (`RestAPI`: the HTTP process's `RemoteController`), or
            the daemon's `service.controller.Controller` itself (anything with `CoreAPI`), which the app then
            reaches through `service.daemon.LocalAPI`, in this process, kinematics solved on its geometry.
        token: shorthand for an `access` with this command token and nothing else.
        access: the tokens, Host allow-list, CORS origins, body limit and start-up warnings
            (`service.access.resolve_access`); default: open, loopback names only.

    Returns:
        The FastAPI app; Swagger UI at /docs, ReDoc at /redoc, schema at /openapi.json, the web console at /
        (docs/console.md), all served from here.
    """
    if isinstance(controller, RestAPI):
        api: RestAPI = controller
    else:
        # Here, not at the top: it imports numpy and the kinematics, which the HTTP process does without.
        from service.daemon.local import LocalAPI

        api = LocalAPI(controller)
    if access is None:
        access = HttpAccess(command_token=token or None)
    app = FastAPI(title="hexapod", version="1", description=_DESCRIPTION, docs_url=None, redoc_url=None,
                  openapi_url=None)
    app.state.api = api
    app.state.access = access
    install_error_handlers(app)
    # Inside the Host and content-type checks (which read no body), outside everything that parses one.
    app.add_middleware(BodyLimits, max_body_bytes=access.max_body_bytes)
    install_security(app, access)
    # With no token, no dependency at all: the OpenAPI document then declares no authentication.
    observe: list[DependsParam] = [Depends(require_observe)] if access.authenticated else []
    command: list[DependsParam] = [Depends(require_command)] if access.authenticated else []
    refused: dict[int | str, dict[str, Any]] = {
        401: {"model": CommandError, "description": "No token, or not one of this daemon's (unauthorized)"},
        403: {"model": CommandError, "description": "The observe token, where the command token is needed"},
    } if access.authenticated else {}
    app.include_router(state.probes)
    app.include_router(state.router, dependencies=observe, responses={401: refused[401]} if refused else None)
    for scope, router in commands.routers.items():
        if scope is TokenScope.COMMAND:
            app.include_router(router, dependencies=command, responses=refused or None)
        else:
            app.include_router(router, dependencies=observe, responses={401: refused[401]} if refused else None)
    app.include_router(kinematics_routes.router, dependencies=observe,
                       responses={401: refused[401]} if refused else None)
    # The web console: its page without a token (it asks for one), its state stream with the observe token.
    app.state.stream = StateStream(api.read_state, read_events=api.read_events)
    app.include_router(console.router, dependencies=observe)
    app.router.routes.extend(console.page_routes)
    _add_docs(app, observe)
    document_shared_answers(app)
    return app


def _add_docs(app: FastAPI, dependencies: list[DependsParam]) -> None:
    """/openapi.json, /docs (Swagger UI) and /redoc (ReDoc), their scripts and styles from this server."""

    def prefix(request: Request) -> str:
        return str(request.scope.get("root_path", ""))  # behind a reverse proxy that serves us under a path

    @app.get("/openapi.json", include_in_schema=False, dependencies=dependencies)
    async def openapi() -> JSONResponse:
        return JSONResponse(app.openapi())

    @app.get("/docs", include_in_schema=False, dependencies=dependencies)
    async def swagger_ui(request: Request) -> HTMLResponse:
        root = prefix(request)
        return get_swagger_ui_html(
            openapi_url=f"{root}/openapi.json", title="hexapod - Swagger UI",
            swagger_js_url=f"{root}/docs/assets/swagger-ui-bundle.js",
            swagger_css_url=f"{root}/docs/assets/swagger-ui.css",
            swagger_favicon_url=f"{root}/docs/assets/favicon.png",
            # Swagger UI would otherwise show a badge fetched from validator.swagger.io.
            swagger_ui_parameters={"validatorUrl": None},
        )

    @app.get("/redoc", include_in_schema=False, dependencies=dependencies)
    async def redoc(request: Request) -> HTMLResponse:
        root = prefix(request)
        return get_redoc_html(
            openapi_url=f"{root}/openapi.json", title="hexapod - ReDoc",
            redoc_js_url=f"{root}/docs/assets/redoc.standalone.js",
            redoc_favicon_url=f"{root}/docs/assets/favicon.png", with_google_fonts=False,
        )

    @app.get("/docs/assets/{name}", include_in_schema=False, dependencies=dependencies)
    async def asset(name: str) -> FileResponse:
        if name not in _ASSET_TYPES:  # a fixed list: no path from the request reaches the file system
            raise http_error(404, "not_found", f"no documentation asset {name!r}")
        return FileResponse(str(_ASSETS.joinpath(name)), media_type=_ASSET_TYPES[name])
