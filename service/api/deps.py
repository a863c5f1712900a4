"""What a route can ask for: the app's plain-data API and, with tokens configured, a token of the right scope.

`require_observe` and `require_command` are what `create_app` puts on the routers when the daemon has a token
(they declare the bearer scheme in the OpenAPI document); `require_token`, on the commands router itself, is
the same command check without that declaration, so an app with no token documents no authentication.

All are async on purpose: FastAPI runs a plain `def` dependency in a worker thread, and the API has no
blocking work that would justify one.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request, Security
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from service.access import HttpAccess
from service.api.contract import RestAPI
from service.api.errors import http_error
from service.api.security import TokenScope, scope_of

__all__ = ["ApiDep", "RestAPI", "get_api", "require_command", "require_observe", "require_token"]


async def get_api(request: Request) -> RestAPI:
    api: RestAPI = request.app.state.api
    return api


ApiDep = Annotated[RestAPI, Depends(get_api)]

# auto_error=False: a missing header is our 401 (with the WWW-Authenticate challenge), not HTTPBearer's 403.
_bearer = HTTPBearer(
    auto_error=False, scheme_name="bearer",
    description="The observe token (reads) or the command token (everything); see docs/deploy.md",
)
_CHALLENGE = {"WWW-Authenticate": 'Bearer realm="hexapod"'}


def _authorize(request: Request, presented: str | None, needed: TokenScope) -> None:
    access: HttpAccess = request.app.state.access
    if not access.authenticated:
        return
    what = f"{request.method} {request.url.path}"
    granted = scope_of(access, presented)
    if granted is None:
        if presented is None:
            message = f"{what} needs 'Authorization: Bearer <token>' (the observe or the command token)"
        else:
            message = f"{what}: the bearer token is not one of this daemon's"
        raise http_error(401, "unauthorized", message, headers=_CHALLENGE)
    if needed is TokenScope.COMMAND and granted is not TokenScope.COMMAND:
        raise http_error(403, "forbidden", f"{what} needs the command token; the observe token only reads",
                         scope=granted.value, needed=needed.value)


def _credentials(credentials: HTTPAuthorizationCredentials | None) -> str | None:
    return None if credentials is None else credentials.credentials


async def require_observe(
    request: Request, credentials: Annotated[HTTPAuthorizationCredentials | None, Security(_bearer)]
) -> None:
    """With tokens configured: 401 unless the request carries the observe or the command token.

    Raises:
        HTTPException: 401 ``unauthorized`` with the Bearer challenge.
    """
    _authorize(request, _credentials(credentials), TokenScope.OBSERVE)


async def require_command(
    request: Request, credentials: Annotated[HTTPAuthorizationCredentials | None, Security(_bearer)]
) -> None:
    """With tokens configured: 401 without a token of this daemon, 403 with the observe token.

    Raises:
        HTTPException: 401 ``unauthorized`` with the Bearer challenge, or 403 ``forbidden`` (``scope``, ``needed``).
    """
    _authorize(request, _credentials(credentials), TokenScope.COMMAND)


async def require_token(request: Request) -> None:
    """`require_command`, reading the header itself: no security scheme in the OpenAPI document."""
    scheme, _, presented = request.headers.get("authorization", "").partition(" ")
    _authorize(request, presented.strip() if scheme.lower() == "bearer" and presented.strip() else None,
               TokenScope.COMMAND)
