"""Who the REST API answers: the Host allow-list, JSON-only request bodies, CORS, and the two token scopes.

The rules come from `service.access.HttpAccess` (the `[http]` section with its tokens read):

- **Host**: a request whose ``Host`` header names no allowed host is refused with 400 before anything else. A
  browser lured to a name the attacker controls, which then resolves to the robot (DNS rebinding), sends that
  name: the allow-list is what keeps such a page from driving the robot from inside the lab's network.
- **Content type**: a POST (or PUT, PATCH) needs ``Content-Type: application/json``, 415 otherwise: a cross-site
  form or a "simple" ``fetch`` can send ``text/plain`` without the browser asking the API first, but not
  ``application/json``. Only a bodiless request without a browser's foreign ``Origin`` may leave it out.
- **CORS**: off (Starlette's `CORSMiddleware` only when `cors_origins` names origins); with it off a browser
  lets no other origin read an answer or send JSON.
- **Scopes**: with a token configured, the observe token reads (state, pose, geometry, kinematics, metrics,
  docs) and the command token does everything; `service.api.deps` asks `scope_of` which one a request holds.
"""

from __future__ import annotations

import enum
import hashlib
import hmac

from fastapi import FastAPI
from starlette.datastructures import Headers
from starlette.middleware.cors import CORSMiddleware
from starlette.types import ASGIApp, Receive, Scope, Send

from service.access import HttpAccess
from service.api.errors import error_response

__all__ = ["HostAllowList", "JsonBodies", "TokenScope", "host_allowed", "install_security", "scope_of"]


class TokenScope(enum.Enum):
    """What a token allows: `OBSERVE` reads, `COMMAND` reads and commands."""

    OBSERVE = "observe"
    COMMAND = "command"


def _digest(token: str) -> bytes:
    return hashlib.sha256(token.encode()).digest()


def scope_of(access: HttpAccess, presented: str | None) -> TokenScope | None:
    """The scope the token `presented` grants under `access`, or None if it is neither configured token.

    Both tokens are always compared, each as a SHA-256 digest with `hmac.compare_digest`: the time taken tells
    neither how much of a guess matched nor its length, nor which token it came close to.

    Args:
        access: the configured tokens.
        presented: the request's bearer token, None if it sent none.

    Returns:
        `TokenScope.COMMAND` for the command token, `TokenScope.OBSERVE` for the observe token, else None.
    """
    if presented is None:
        return None
    given = _digest(presented)
    command = access.command_token is not None and hmac.compare_digest(given, _digest(access.command_token))
    observe = access.observe_token is not None and hmac.compare_digest(given, _digest(access.observe_token))
    if command:
        return TokenScope.COMMAND
    return TokenScope.OBSERVE if observe else None


def _host_name(header: str) -> str:
    """``example.org:8000`` → ``example.org``; ``[::1]:8000`` → ``::1``; lower case, no trailing dot."""
    name = header.strip().lower()
    if name.startswith("["):
        name = name[1:].partition("]")[0]
    elif name.count(":") == 1:
        name = name.partition(":")[0]
    return name.rstrip(".")


def host_allowed(header: str, allowed: tuple[str, ...]) -> bool:
    """True if the Host header value `header` names one of `allowed`.

    Args:
        header: the Host header as sent (``name``, ``name:port``, ``[v6]:port``); empty if there was none.
        allowed: lower-case names and addresses, ``*.domain`` (its subdomains) or ``*`` (any).

    Returns:
        Whether the request may go on.
    """
    name = _host_name(header)
    if not name:
        return False
    for pattern in allowed:
        if pattern == "*" or pattern == name:
            return True
        if pattern.startswith("*.") and name.endswith(pattern[1:]):
            return True
    return False


class HostAllowList:
    """ASGI middleware: 400 unless the request's Host header names an allowed host.

    Starlette's `TrustedHostMiddleware` does the same job but answers in plain text, not in the API's one error
    shape, and takes the name before the first ``:``, which cuts an IPv6 address such as ``[::1]:8000``.
    """

    def __init__(self, app: ASGIApp, allowed: tuple[str, ...]) -> None:
        self.app = app
        self.allowed = allowed

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] in ("http", "websocket"):
            host = Headers(scope=scope).get("host", "")
            if not host_allowed(host, self.allowed):
                shown = f"Host {host!r}" if host else "no Host header"
                response = error_response(
                    400, "host_not_allowed",
                    f"{shown} is not one of this daemon's names: add it to http.allowed_hosts",
                    allowed=list(self.allowed))
                await response(scope, receive, send)
                return
        await self.app(scope, receive, send)


class JsonBodies:
    """ASGI middleware: 415 for a POST, PUT or PATCH that is not JSON.

    ``Content-Type`` must be ``application/json`` (parameters such as ``charset`` aside). A request with no body
    may leave it out (``curl -XPOST .../v1/enable``), unless a browser sent it from another origin (its
    ``Origin`` header is not one of `cors_origins`): that is the one cross-site request a page can make without
    the browser asking the API first, and the one the content type alone cannot tell apart.
    """

    METHODS = frozenset({"POST", "PUT", "PATCH"})

    def __init__(self, app: ASGIApp, cors_origins: tuple[str, ...] = ()) -> None:
        self.app = app
        self.cors_origins = cors_origins

    def refusal(self, method: str, headers: Headers) -> str | None:
        """Why a `method` request with `headers` is refused (the 415's message), or None if it may go on.

        Args:
            method: POST, PUT or PATCH.
            headers: the request's headers.

        Returns:
            The reason, naming what was sent, or None.
        """
        given = headers.get("content-type")
        if given is not None:
            if given.partition(";")[0].strip().lower() == "application/json":
                return None
            return f"{method} needs 'Content-Type: application/json', not {given!r}"
        if headers.get("transfer-encoding") or headers.get("content-length", "0").strip() != "0":
            return f"{method} with a body needs 'Content-Type: application/json' (none was given)"
        origin = headers.get("origin")
        if origin is not None and origin not in self.cors_origins:
            return (f"{method} from the web page at {origin!r} needs 'Content-Type: application/json', "
                    "even without a body")
        return None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope["method"] in self.METHODS:
            why = self.refusal(scope["method"], Headers(scope=scope))
            if why is not None:
                await error_response(415, "unsupported_media_type", why)(scope, receive, send)
                return
        await self.app(scope, receive, send)


def install_security(app: FastAPI, access: HttpAccess) -> None:
    """Add the Host, content-type and (if origins are configured) CORS middleware to `app`.

    The Host check is outermost, so a request under a foreign name gets nothing else, CORS answers preflights
    before the content type is checked, and the content type is checked before any body is read.

    Args:
        app: the app `create_app` builds.
        access: its allowed hosts and CORS origins.
    """
    app.add_middleware(JsonBodies, cors_origins=access.cors_origins)
    if access.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=list(access.cors_origins),
            allow_methods=["GET", "POST"],
            allow_headers=["Authorization", "Content-Type"],
            allow_credentials=False,  # bearer tokens, never cookies: nothing a browser adds by itself
            max_age=600,
        )
    app.add_middleware(HostAllowList, allowed=access.allowed_hosts)
