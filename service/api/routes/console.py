"""The web console (docs/console.md): its page and files at ``/`` and ``/console/...``, and its state stream.

The page and its files hold no data of the robot, so they are served without a token: the page is what asks for
one (and keeps it in the browser's session storage). They are plain Starlette routes, outside the OpenAPI
document. Everything the page then reads or commands goes through the API's routes with their token scopes,
the state stream (``GET /v1/stream``, the observe token) included. Every console response carries a
Content-Security-Policy that lets the page load and connect to this server only: nothing it does can reach the
internet, and no script injected into it could send the robot's data elsewhere.
"""

from __future__ import annotations

from collections.abc import AsyncIterator

from fastapi import APIRouter, Request
from fastapi.responses import StreamingResponse
from starlette.responses import FileResponse, RedirectResponse, Response
from starlette.routing import Route

from service.access import HttpAccess
from service.api.errors import http_error
from service.api.routes._responses import answers
from service.api.stream import StateStream
from service.console import STATIC

__all__ = ["CSP", "page_routes", "router"]

CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; connect-src 'self'; "
       "object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'")
_HEADERS = {
    "Content-Security-Policy": CSP,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    # The files change with the installed package, and a robot's console must not run yesterday's script.
    "Cache-Control": "no-cache",
}
_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
          ".css": "text/css; charset=utf-8", ".md": "text/markdown; charset=utf-8",
          ".LICENSE": "text/plain; charset=utf-8", ".png": "image/png", ".svg": "image/svg+xml"}


def _listing(folder: str) -> dict[str, str]:
    """The files of ``STATIC/folder`` that may be served, by name, with their media types."""
    directory = STATIC.joinpath(folder) if folder else STATIC
    found: dict[str, str] = {}
    for entry in directory.iterdir():
        suffix = "." + entry.name.rpartition(".")[2]
        if entry.is_file() and suffix in _TYPES:
            found[entry.name] = _TYPES[suffix]
    return found


# Fixed at import, from the installed package: no path taken from a request ever reaches the file system.
_FILES = {"": _listing(""), "vendor": _listing("vendor")}


def _file(folder: str, name: str) -> Response:
    media_type = _FILES[folder].get(name)
    if media_type is None:
        raise http_error(404, "not_found", f"the console has no file {name!r}")
    path = STATIC.joinpath(folder, name) if folder else STATIC.joinpath(name)
    return FileResponse(str(path), media_type=media_type, headers=_HEADERS)


async def _index(request: Request) -> Response:
    return _file("", "index.html")


async def _console_file(request: Request) -> Response:
    return _file("", str(request.path_params["name"]))


async def _vendor_file(request: Request) -> Response:
    return _file("vendor", str(request.path_params["name"]))


async def _console_root(request: Request) -> Response:
    return RedirectResponse("/", headers=_HEADERS)


page_routes = [
    Route("/", _index, methods=["GET", "HEAD"]),
    Route("/console", _console_root, methods=["GET", "HEAD"]),
    Route("/console/vendor/{name}", _vendor_file, methods=["GET", "HEAD"]),
    Route("/console/{name}", _console_file, methods=["GET", "HEAD"]),
]
"""The page and its files; no token (the page asks for it)."""

router = APIRouter(tags=["console"], responses=answers(400))


def _same_origin(request: Request, access: HttpAccess) -> bool:
    origin = request.headers.get("origin")
    if origin is None:  # not a cross-origin browser request (a browser sends none for its own page's GET)
        return True
    own = f"{request.url.scheme}://{request.headers.get('host', '')}"
    return origin == own or origin in access.cors_origins


@router.get("/v1/stream", include_in_schema=False)
async def get_stream(request: Request) -> StreamingResponse:
    """Server-sent events: ``state`` (GET /v1/state's body) at most 50 times a second, ``event`` (what changed),
    and ``unavailable`` (the daemon did not answer: the stream ends; reconnect)."""
    access: HttpAccess = request.app.state.access
    if not _same_origin(request, access):
        raise http_error(403, "forbidden_origin",
                         f"the state stream is for this server's own pages, not {request.headers['origin']!r} "
                         "(add it to http.cors_origins to allow it)")
    stream: StateStream = request.app.state.stream

    async def chunks() -> AsyncIterator[bytes]:
        # Subscribed here, not before: a client gone before the body started never runs this, nor leaks a place.
        subscription = stream.subscribe()
        try:
            async for chunk in subscription:
                yield chunk
        finally:
            subscription.close()

    # No buffering by a reverse proxy (nginx reads this), and no caching of a live answer.
    return StreamingResponse(chunks(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})
