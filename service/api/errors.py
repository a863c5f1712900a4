"""How the daemon's errors become HTTP responses: one table, so REST clients see one shape per cause.

Controller refusals (wrong mode) are 409, a control core the API cannot reach is 503, a goal or pose the robot
cannot do is 422, anything unexpected is a 500 with the traceback in the log — and the server keeps serving.
"""

from __future__ import annotations

import logging
import math
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from kinematics import ForwardKinematicsDiverged, UnreachablePose
from service.model import ControllerError, CoreUnavailable, FaultLatched, NotConnected, NotEnabled, Superseded
from service.trajectory import GoalTooFast, InvalidGoal, PathRefused

__all__ = ["CatchAllMiddleware", "install_error_handlers"]

log = logging.getLogger(__name__)

# Most specific first: a subclass of NotEnabled must not be reported as its parent's code by accident.
_CONTROLLER_CODES: tuple[tuple[type[ControllerError], str], ...] = (
    (NotConnected, "not_connected"),
    (NotEnabled, "not_enabled"),
    (FaultLatched, "fault_latched"),
    (Superseded, "superseded"),
)


def _detail(status: int, **detail: Any) -> JSONResponse:
    return JSONResponse(status_code=status, content={"detail": detail})


async def _controller_error(request: Request, exc: Exception) -> JSONResponse:
    code = next((c for cls, c in _CONTROLLER_CODES if isinstance(exc, cls)), "controller_error")
    return _detail(409, error=code, message=str(exc) or type(exc).__name__)


async def _core_unavailable(request: Request, exc: Exception) -> JSONResponse:
    return _detail(503, error="core_unavailable", message=str(exc))


async def _path_refused(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, PathRefused)
    return _detail(422, **exc.detail(), message=str(exc))


async def _too_fast(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, GoalTooFast)
    return _detail(422, error="too_fast", limit=exc.limit, minimum_duration=exc.minimum, message=str(exc))


async def _invalid_goal(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, InvalidGoal)
    return _detail(422, error="invalid_goal", field=exc.field, message=str(exc))


async def _unreachable(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, UnreachablePose)
    return _detail(
        422,
        error="unreachable",
        arms=[int(a) for a in exc.arms],
        reasons=list(exc.reasons),
        message=str(exc),
    )


async def _diverged(request: Request, exc: Exception) -> JSONResponse:
    return _detail(422, error="fk_diverged", message=f"forward kinematics did not converge: {exc}")


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)  # 'nan', 'inf': JSON has no literal for them
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


async def _validation_error(request: Request, exc: Exception) -> JSONResponse:
    # FastAPI's default body echoes the offending input; when that input is NaN or infinity (exactly what
    # FiniteFloat refuses), a strict JSON encoder cannot write it and the 422 would turn into a 500.
    assert isinstance(exc, RequestValidationError)
    return JSONResponse(status_code=422, content={"detail": _json_safe(jsonable_encoder(exc.errors()))})


def install_error_handlers(app: FastAPI) -> None:
    """Register the domain-error → HTTP mapping on `app`."""
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(ControllerError, _controller_error)
    app.add_exception_handler(CoreUnavailable, _core_unavailable)  # the more specific class wins
    app.add_exception_handler(PathRefused, _path_refused)
    app.add_exception_handler(GoalTooFast, _too_fast)
    app.add_exception_handler(InvalidGoal, _invalid_goal)
    app.add_exception_handler(UnreachablePose, _unreachable)
    app.add_exception_handler(ForwardKinematicsDiverged, _diverged)
    app.add_middleware(CatchAllMiddleware)


class CatchAllMiddleware:
    """Turn an exception no handler claimed into a logged 500, without letting it reach the server.

    Starlette's own last-resort handler answers 500 too, but then re-raises, so the traceback is logged twice
    and an embedding test client sees the exception; here it stops.
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def tracking_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, receive, tracking_send)
        except Exception as exc:
            log.exception("unhandled error in %s %s", scope.get("method"), scope.get("path"))
            if started:
                # Headers are out already; the server closes the connection, which is all that is left to do.
                return
            response = _detail(500, error="internal", message=f"internal error: {type(exc).__name__}: {exc}")
            await response(scope, receive, send)
