"""What a route can ask for: the app's plain-data API and, for commands, a valid bearer token.

Both are async on purpose: FastAPI runs a plain `def` dependency in a worker thread, and the API has no
blocking work that would justify one.
"""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from service.api.contract import RestAPI

__all__ = ["ApiDep", "RestAPI", "get_api", "require_token"]


async def get_api(request: Request) -> RestAPI:
    api: RestAPI = request.app.state.api
    return api


ApiDep = Annotated[RestAPI, Depends(get_api)]

# auto_error=False: a missing header is our 401 (with the WWW-Authenticate challenge), not HTTPBearer's 403.
_bearer = HTTPBearer(
    auto_error=False, description="Required on commands when the daemon has a token configured"
)


async def require_token(
    request: Request, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]
) -> None:
    """Refuse the request with 401 unless the app has no token or the request carries `Bearer <token>`."""
    expected: str | None = request.app.state.token
    if not expected:
        return
    # compare_digest so the comparison time does not tell an attacker how much of a guess was right.
    if credentials is None or not hmac.compare_digest(credentials.credentials.encode(), expected.encode()):
        raise HTTPException(
            status_code=status.HTTP_401_UNAUTHORIZED,
            detail={"error": "unauthorized", "message": "this command needs 'Authorization: Bearer <token>'"},
            headers={"WWW-Authenticate": "Bearer"},
        )
