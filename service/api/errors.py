"""How the daemon's errors become HTTP responses: every refusal is a `Refusal`, rendered here as it says.

Which refusal each cause is (409 for a controller in the wrong mode, 503 for a control core that does not answer,
422 for a goal or pose the robot cannot do) is decided where the controller is, by one table
(`service.api.refusals`), so that REST clients see one shape per cause in either process. Here: the `Refusal`,
an invalid request body (422), and anything unexpected, a 500 with the traceback in the log — and the server
keeps serving.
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

from service.api.contract import Refusal, RemoteError

__all__ = ["CatchAllMiddleware", "install_error_handlers"]

log = logging.getLogger(__name__)


def _detail(status: int, **detail: Any) -> JSONResponse:
    return JSONResponse(status_code=status, content={"detail": detail})


async def _refusal(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, Refusal)
    return _detail(exc.status, **exc.detail)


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
    app.add_exception_handler(Refusal, _refusal)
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
            # The daemon's error by its own name, as one process would have answered.
            kind = exc.kind if isinstance(exc, RemoteError) else type(exc).__name__
            response = _detail(500, error="internal", message=f"internal error: {kind}: {exc}")
            await response(scope, receive, send)
