"""The error answers each kind of route can give, for the OpenAPI document: one place that says which statuses a
route lists, each with its body's schema (all the one error shape, ``{"detail": {"error", "message", ...}}``).

401 and 403 are listed by `service.api.app` only when the daemon has tokens; 404 (no such path) and 405 (a method
the path does not have) belong to no route: `service.api.app` lists them among the document's shared responses.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI

from service.api.limits import MAX_HEADER_BYTES
from service.schemas import CommandError, LimitError, ValidationErrorOut

__all__ = ["ANSWERS", "answers", "document_shared_answers"]

Responses = dict[int | str, dict[str, Any]]

ANSWERS: Responses = {
    400: {
        "model": CommandError,
        "description": "The Host header is not one the daemon answers to (host_not_allowed), or the request is not "
        "HTTP/1.1 the server can read (bad_request: a malformed request line, header or Content-Length)",
    },
    401: {"model": CommandError, "description": "A token is configured and the request carries none, or not it"},
    403: {"model": CommandError, "description": "The token's scope does not cover this endpoint"},
    404: {"model": CommandError, "description": "No such path (not_found)"},
    405: {"model": CommandError, "description": "The path has no such method (method_not_allowed)"},
    409: {
        "model": CommandError,
        "description": "Not allowed in the current mode (not_enabled, fault_latched, not_connected), or "
        "overtaken by a later command before the MCU confirmed it (superseded)",
    },
    413: {"model": LimitError, "description": "The body is larger than the limit (too_large), not read"},
    415: {"model": CommandError, "description": "A POST whose body is not application/json"},
    422: {
        "model": ValidationErrorOut | LimitError,
        "description": "The body is not one strict JSON text or does not fit the schema (invalid_request: "
        "malformed, a key named twice in one object, a UTF-8 byte-order mark, invalid UTF-8; mistyped, out of "
        "bounds, missing or unknown fields; each named in `errors`), or nests too deep or holds too many items "
        "(too_deep, too_many_items)",
    },
    503: {
        "model": CommandError,
        "description": "The control core did not answer (core_unavailable), or too many solves are in flight "
        "(busy)",
    },
}


def answers(*statuses: int, **overrides: dict[str, Any]) -> Responses:
    """The `responses` of a route that can answer ``statuses``, from `ANSWERS`.

    Args:
        statuses: the HTTP statuses the route may answer besides its success.
        overrides: ``s422={...}`` replaces status 422's entry (a route with refusals of its own).

    Returns:
        FastAPI's ``responses`` mapping.
    """
    chosen: Responses = {status: ANSWERS[status] for status in statuses}
    for key, entry in overrides.items():
        chosen[int(key.removeprefix("s"))] = entry
    return chosen


# Answers of the app as a whole: to no operation in particular, so listed once, in the document's components.
_SHARED = {
    "NotFound": (404, "No such path: any path not in this document (not_found)"),
    "MethodNotAllowed": (405, "A method the path does not have (method_not_allowed), with the `Allow` header"),
    "BadRequest": (400, "A Host header the daemon does not answer to (host_not_allowed), or a request that is not "
                   "HTTP/1.1 the server can read (bad_request)"),
    "ContentTooLarge": (413, "A body larger than the limit (too_large), refused unread"),
    "HeadersTooLarge": (
        431, f"Request line and headers larger than {MAX_HEADER_BYTES // 1024} KiB (headers_too_large)"),
}
_LIMIT_ANSWERS = (413, 431)  # refused by a size limit: the body names it (LimitError's `limit`)


def document_shared_answers(app: FastAPI) -> None:
    """List the app-wide answers (404, 405, 400, 413, 431) in `app`'s OpenAPI document, under components/responses."""
    build = app.openapi

    def openapi() -> dict[str, Any]:
        schema = build()  # FastAPI builds it once and keeps it: this adds to that one dict, idempotently
        responses = schema.setdefault("components", {}).setdefault("responses", {})
        for name, (status, description) in _SHARED.items():
            model = "LimitError" if status in _LIMIT_ANSWERS else "CommandError"
            responses[name] = {
                "description": f"{status}: {description}",
                "content": {"application/json": {"schema": {"$ref": f"#/components/schemas/{model}"}}},
            }
        return schema

    app.openapi = openapi  # type: ignore[method-assign]
