"""Endpoints that change what the robot does, one per declared command (`service.commands`), none written out.

Each route takes its command's request as its body (none for a command without one), runs it through the API's
`command`, and answers the declared result, or the mode after a command that has none. Its OpenAPI entry comes
from the declaration too: summary, status, response model, and the refusals it lists beside the answers any
POST can get before the daemon sees it (Host, size, content type, schema). With a token configured, each needs
`Authorization: Bearer` with the token of its scope.
"""

from __future__ import annotations

import functools
import inspect
import operator
from collections.abc import Awaitable, Callable, Iterable
from typing import Any

from fastapi import APIRouter, Depends
from fastapi.params import Depends as DependsParam
from pydantic import BaseModel

from service.api.deps import ApiDep, require_token
from service.api.routes._responses import ANSWERS, Responses
from service.api.security import TokenScope
from service.commands import COMMANDS, Command, Refusals

__all__ = ["POST_ANSWERS", "build_routers", "responses", "routers"]

POST_ANSWERS = (400, 413, 415, 422)
"""What any POST can be answered by the HTTP process alone: a foreign Host, a body too large, not JSON, not the
schema (or nested too deep, too many items)."""

# The check each scope's routes carry themselves, whatever the app adds: a command route stays guarded even
# in an app that includes it without `require_command`; `create_app` adds the documented checks.
_GUARDS: dict[TokenScope, list[DependsParam]] = {TokenScope.COMMAND: [Depends(require_token)], TokenScope.OBSERVE: []}


def _entry(refusals: Refusals) -> dict[str, Any]:
    if not refusals.models:
        return ANSWERS[refusals.status]
    return {"model": functools.reduce(operator.or_, refusals.models), "description": refusals.description}


def responses(command: Command) -> Responses:
    """The OpenAPI ``responses`` of ``command``'s route, by status: the POST answers and its declared refusals."""
    entries: Responses = {status: ANSWERS[status] for status in POST_ANSWERS}
    entries.update({refusals.status: _entry(refusals) for refusals in command.errors})
    return dict(sorted(entries.items(), key=lambda item: int(item[0])))


def _endpoint(command: Command) -> Callable[..., Awaitable[Any]]:
    """The route's function: FastAPI reads the body's model and the API dependency from its signature."""
    if command.request is None:

        async def endpoint(api: ApiDep) -> Any:
            answer = await api.command(command, None)
            if command.result is None:
                return {"mode": (await api.read_state())["mode"]}
            return answer

        return endpoint

    async def with_body(body: BaseModel, api: ApiDep) -> Any:
        return await api.command(command, body)

    parameters = list(inspect.signature(with_body).parameters.values())
    with_body.__signature__ = inspect.Signature(  # type: ignore[attr-defined]
        [parameters[0].replace(annotation=command.request), parameters[1].replace(annotation=ApiDep)])
    return with_body


def _add(router: APIRouter, command: Command) -> None:
    # The name FastAPI's operationId is made from, as when each route was a function: post_goal, post_enable.
    name = f"{command.method.lower()}_{command.path.rstrip('/').rsplit('/', 1)[-1]}"
    router.add_api_route(
        command.path, _endpoint(command), methods=[command.method], name=name, status_code=command.status,
        response_model=command.response, summary=command.summary, responses=responses(command),
    )


def build_routers(commands: Iterable[Command] = COMMANDS) -> dict[TokenScope, APIRouter]:
    """One router per token scope, with a route for each of ``commands`` needing it, in their order."""
    built: dict[TokenScope, APIRouter] = {}
    for command in commands:
        scope = TokenScope(command.scope)
        if scope not in built:
            built[scope] = APIRouter(tags=["commands"], dependencies=_GUARDS[scope])
        _add(built[scope], command)
    return built


routers = build_routers()
"""The routers of `COMMANDS`, by the scope their routes need (`service.api.app` includes each with its check)."""
