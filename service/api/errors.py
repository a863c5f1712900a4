"""How every refusal becomes an HTTP response, in one shape: ``{"detail": {"error": <code>, "message": ..., ...}}``.

Which refusal each cause of the daemon is (409 for a controller in the wrong mode, 503 for a control core that does
not answer, 422 for a goal or pose the robot cannot do) is decided where the controller is, by one table
(`service.api.refusals`), so that REST clients see one shape per cause in either process. Here: the `Refusal`, an
invalid request body (422, its field list inside the shape), Starlette's own answers (404 for an unknown path, 405
for a wrong method, any `HTTPException` a dependency raises) and anything unexpected, a 500 with the traceback in
the log — and the server keeps serving.

`error_response` and `http_error` are for every other part of the app that refuses a request (authentication, the
Host and content-type checks, the body limits), so that all answers have this one shape; `invalid_request` is the
422 of a body that does not fit, for the body limits' strict JSON check as for the schemas.
"""

from __future__ import annotations

import http
import logging
import math
from collections.abc import Mapping
from typing import Any

from fastapi import FastAPI, HTTPException, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.api.contract import Refusal, RemoteError

__all__ = [
    "CatchAllMiddleware",
    "error_body",
    "error_response",
    "http_error",
    "install_error_handlers",
    "invalid_request",
]

log = logging.getLogger(__name__)

# The codes of Starlette's own refusals, which carry only a phrase ("Not Found"): one name per status, the same
# snake_case as the daemon's codes.
_CODES: dict[int, str] = {
    400: "bad_request",
    401: "unauthorized",
    403: "forbidden",
    404: "not_found",
    405: "method_not_allowed",
    409: "conflict",
    413: "too_large",
    415: "unsupported_media_type",
    422: "invalid_request",
    503: "unavailable",
}


def _code(status: int) -> str:
    if status in _CODES:
        return _CODES[status]
    try:
        return http.HTTPStatus(status).phrase.lower().replace(" ", "_").replace("-", "_")
    except ValueError:
        return "error"


def error_body(error: str, message: str, **extra: Any) -> dict[str, Any]:
    """The one error body: ``{"detail": {"error": error, "message": message, **extra}}``.

    Args:
        error: the machine-readable cause, snake_case (``not_found``, ``too_large``, ``forbidden``).
        message: what a person reads: the cause, and the limit or the setting when there is one.
        extra: further JSON-ready fields of the detail (``limit``, ``field``, ``errors``).

    Returns:
        The JSON-ready body.
    """
    return {"detail": {"error": error, "message": message, **extra}}


def error_response(
    status: int, error: str, message: str, *, headers: Mapping[str, str] | None = None, **extra: Any
) -> JSONResponse:
    """A refusal as a response in the one error shape (for middleware, which answers without raising).

    Args:
        status: the HTTP status (400, 401, 403, 413, 415, ...).
        error: the machine-readable cause (see `error_body`).
        message: the human-readable explanation.
        headers: extra response headers (``WWW-Authenticate``, ``Allow``).
        extra: further JSON-ready fields of the detail.

    Returns:
        The `JSONResponse`, an ASGI app: ``await error_response(...)(scope, receive, send)``.
    """
    return JSONResponse(
        status_code=status, content=error_body(error, message, **extra), headers=dict(headers or {})
    )


def http_error(
    status: int, error: str, message: str, *, headers: Mapping[str, str] | None = None, **extra: Any
) -> HTTPException:
    """A refusal to raise from a route or a dependency; rendered in the one error shape.

    Args:
        status: the HTTP status.
        error: the machine-readable cause (see `error_body`).
        message: the human-readable explanation.
        headers: extra response headers (``WWW-Authenticate``).
        extra: further JSON-ready fields of the detail.

    Returns:
        The exception (``raise http_error(401, "unauthorized", "...")``).
    """
    return HTTPException(
        status_code=status,
        detail={"error": error, "message": message, **extra},
        headers=dict(headers) if headers else None,
    )


async def _refusal(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, Refusal)
    return JSONResponse(status_code=exc.status, content={"detail": exc.detail})


async def _http_exception(request: Request, exc: Exception) -> JSONResponse:
    # Starlette's 404 and 405 (and an HTTPException with a plain string) carry only a phrase: give them a code.
    assert isinstance(exc, StarletteHTTPException)
    detail = exc.detail
    if isinstance(detail, Mapping) and "error" in detail:
        body: dict[str, Any] = {"detail": jsonable_encoder(dict(detail))}
    else:
        body = error_body(_code(exc.status_code), str(detail))
    return JSONResponse(status_code=exc.status_code, content=body, headers=exc.headers)


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)  # 'nan', 'inf': JSON has no literal for them
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def _where(loc: Any) -> str:
    # ("body", "pose", "x") → "pose.x"; list indices as [i]. "body" itself says nothing a client did not send.
    parts = [str(p) for p in loc if p != "body"] if isinstance(loc, list | tuple) else [str(loc)]
    text = ""
    for part in parts:
        text += f"[{part}]" if part.isdigit() else (f".{part}" if text else part)
    return text or "body"


def _line(error: Mapping[str, Any]) -> str:
    # A body that is not JSON at all has only a position to point at: say so, and why, rather than "[12]: ...".
    if error.get("type") == "json_invalid":
        loc, ctx = list(error.get("loc", ())), error.get("ctx") or {}
        at = f" at character {loc[-1]}" if loc and isinstance(loc[-1], int) else ""
        return f"body: not JSON{at}: {ctx.get('error', error.get('msg', ''))}"
    return f"{_where(error.get('loc', ()))}: {error.get('msg', '')}"


def invalid_request(errors: list[dict[str, Any]]) -> JSONResponse:
    """The 422 ``invalid_request`` of a body that does not fit: the message names the first five offenders.

    Args:
        errors: one ``{"loc", "msg", "type", "ctx"?}`` per offence, JSON-ready; the input itself is never in them
            (a 300-digit number or a 60 KiB array would come back whole): the location and the bound say what
            was wrong.

    Returns:
        The response, also an ASGI app (for middleware).
    """
    shown = errors[:5]
    message = "; ".join(_line(e) for e in shown)
    if len(errors) > len(shown):
        message += f"; and {len(errors) - len(shown)} more"
    return JSONResponse(
        status_code=422, content=error_body("invalid_request", message or "invalid request", errors=errors)
    )


async def _validation_error(request: Request, exc: Exception) -> JSONResponse:
    # Not FastAPI's default list: the one error shape, the field list inside it, the input not echoed.
    assert isinstance(exc, RequestValidationError)
    errors = []
    for e in exc.errors():
        item: dict[str, Any] = {"loc": list(e.get("loc", ())), "msg": str(e.get("msg", "")), "type": e.get("type")}
        if e.get("ctx"):
            item["ctx"] = _json_safe(jsonable_encoder(e["ctx"], custom_encoder={Exception: str}))
        errors.append(item)
    return invalid_request(errors)


def install_error_handlers(app: FastAPI) -> None:
    """Register the refusal → HTTP mapping on `app`: every answer but a 2xx in the one error shape."""
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(StarletteHTTPException, _http_exception)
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
            response = error_response(500, "internal", f"internal error: {kind}: {exc}")
            await response(scope, receive, send)
