"""The commands, each declared once: what the REST routes, the HTTP channel and the CLI are all made from.

A command is what changes what the robot does (enable, disable, stop, reset, a goal). Its `Command` says its
name, its request and result types, the refusals it can answer, the token scope it needs, its REST method, path,
success status and summary, and its CLI subcommand. The front ends derive from `COMMANDS`, none writes a command
out: `service.api.routes.commands` makes one route per declaration, `service.api.client.RemoteController` one
method, `service.api.wire` the channel's calls (and its fingerprint from the types), the daemon's answers one
entry each (`service.daemon.local`, running ``Controller.<name>``), `service.client` one subcommand.

Both processes import this module, so it holds plain data only: pydantic models in mm/deg (those of
`service.schemas`, so that the OpenAPI document names them as it always has), no numpy, no `kinematics`, and
no web framework (the daemon must not load FastAPI, Starlette or uvicorn). The SI side, a pose in mm/deg made a
`kinematics.Pose`, is the daemon's, in one place (`service.daemon.local`).

Adding a command: docs/architecture.md, "Adding a command".
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

from pydantic import BaseModel

from service.schemas import (
    CommandError,
    GoalAcceptedOut,
    GoalRefused,
    GoalRequest,
    GoalTooFastError,
    LimitError,
    ModeOut,
    ValidationErrorOut,
)

__all__ = [
    "COMMANDS",
    "Cli",
    "Command",
    "Option",
    "Refusals",
    "ResultMismatch",
    "Scope",
    "by_name",
    "check_result",
]

Scope = Literal["observe", "command"]
"""The token a command needs: the values of `service.api.security.TokenScope` (which imports Starlette)."""


@dataclass(frozen=True, slots=True)
class Refusals:
    """The refusals a command can answer with one HTTP status: their ``error`` codes (docs/api.md's table).

    Args:
        status: 409, 422, 503...
        codes: the codes `service.daemon.refusals` gives the causes this command can meet.
        models, description: the OpenAPI entry, where this command's is its own (a goal's 422 has bodies no
            other command has); empty: the entry every route shares (`service.api.routes._responses.ANSWERS`).
    """

    status: int
    codes: tuple[str, ...]
    models: tuple[type[BaseModel], ...] = ()
    description: str = ""


@dataclass(frozen=True, slots=True)
class Option:
    """How the CLI shows one field of a command's request, where the field's own description would not do."""

    field: str
    help: str
    metavar: str | None = None


@dataclass(frozen=True, slots=True)
class Cli:
    """A command as a `hexapod` subcommand (`service.client`).

    Args:
        name: the subcommand (``move`` for the goal).
        help: its line in ``hexapod --help``, and its description unless `description` is given.
        description: what ``hexapod NAME --help`` says first.
        options: how a field of the request is shown; a field not named takes its description. A nested model
            (the pose) is one positional argument per field, with the unit in brackets at the end of each
            field's description; a bool a switch; any other an option (``--duration``), left out when not given.
        summary: the line printed on success, formatted with the answer's fields.
    """

    name: str
    help: str
    description: str | None = None
    options: tuple[Option, ...] = ()
    summary: str = "mode: {mode}"


@dataclass(frozen=True, slots=True)
class Command:
    """One command, as every front end sees it.

    Args:
        name: the daemon's call for it, and the `service.controller.Controller` method that runs it.
        path, method, status, summary: its REST route (``POST /v1/enable``, 200) and the OpenAPI summary.
        errors: the refusals it can answer, by status (`Refusals`).
        request: its body's model (validated in the HTTP process, and again in the daemon); None: no body.
        result: what the daemon answers, checked against this model before it is sent (`check_result`);
            None: nothing of its own, and the route answers the mode after it (`ModeOut`), read from the state.
        scope: the token it needs when tokens are configured.
        cli: its `hexapod` subcommand; None: none.
    """

    name: str
    path: str
    summary: str
    errors: tuple[Refusals, ...]
    request: type[BaseModel] | None = None
    result: type[BaseModel] | None = None
    method: str = "POST"
    status: int = 200
    scope: Scope = "command"
    cli: Cli | None = None

    @property
    def response(self) -> type[BaseModel]:
        """The REST answer's model: the result, or the mode after a command without one."""
        return ModeOut if self.result is None else self.result


class ResultMismatch(TypeError):
    """What the daemon was about to answer for a command does not fit its declared result: a bug, a 500."""


def check_result(command: Command, value: Any) -> Any:
    """``value`` as the answer to ``command``: the declared result's fields, JSON-ready, or None.

    Checked as JSON would be read against the result's schema (the one `service.api.wire.CHANNEL` covers), so
    that what the HTTP process receives is what both ends declared, whatever the daemon's code produced.

    Raises:
        ResultMismatch: ``value`` does not fit ``command.result`` (or is not None for a command without one).
    """
    if command.result is None:
        if value is not None:
            raise ResultMismatch(f"{command.name} answers nothing, not {type(value).__name__}")
        return None
    try:
        checked = command.result.model_validate_json(json.dumps(value, allow_nan=False), strict=True)
    except (ValueError, TypeError) as exc:  # not JSON, or not the schema (pydantic's ValidationError is a ValueError)
        raise ResultMismatch(f"{command.name}: its result does not fit {command.result.__name__}: {exc}") from None
    return checked.model_dump(mode="json")


def by_name(commands: Iterable[Command]) -> Mapping[str, Command]:
    """``commands`` by `Command.name`, refusing two of one name (each front end would keep only one)."""
    table: dict[str, Command] = {}
    for command in commands:
        if command.name in table:
            raise ValueError(f"two commands named {command.name!r}")
        table[command.name] = command
    return table


# Every command's 409 and 503: the shared OpenAPI entries, each command's codes its own.
def _conflict(*codes: str) -> Refusals:
    return Refusals(409, (*codes, "controller_error"))


_UNAVAILABLE = Refusals(503, ("core_unavailable",))

_GOAL_REFUSED = Refusals(
    422, ("unreachable", "drive_limit", "singular", "too_fast", "invalid_goal"),
    models=(GoalRefused, GoalTooFastError, ValidationErrorOut, LimitError, CommandError),
    description="Path refused (unreachable, drive_limit, singular), too fast for the limits "
    "(too_fast), a goal the planner cannot take (invalid_goal, naming its `field`), or a body that does "
    "not fit the schema (invalid_request: mistyped, out of bounds, missing or unknown fields, each "
    "named in `errors`) or nests too deep or holds too many items (too_deep, too_many_items)",
)

# In the order of the OpenAPI document's paths.
COMMANDS: tuple[Command, ...] = (
    Command(
        "submit_goal", "/v1/goal", "Move to a pose; the whole path is checked before anything moves",
        errors=(_conflict("not_enabled", "fault_latched", "not_connected"), _GOAL_REFUSED, _UNAVAILABLE),
        request=GoalRequest, result=GoalAcceptedOut, status=202,
        cli=Cli("move", "move the platform to a pose (mm, deg)",
                description="Move to X Y Z (mm) ROLL PITCH YAW (deg, about the fixed base axes).",
                options=(Option("duration", "take this long (seconds)", metavar="S"),
                         Option("relative", "add the pose to the current goal")),
                summary="goal {id} accepted, duration {duration:.3f} s"),
    ),
    Command(
        "enable", "/v1/enable", "Power the drives and hold the current pose",
        errors=(_conflict("not_connected", "fault_latched", "superseded"), _UNAVAILABLE),
        cli=Cli("enable", "power the drives and hold the current pose"),
    ),
    Command(
        "disable", "/v1/disable",
        "Drives off; measured poses keep flowing (the robot becomes a 6-DOF input device)",
        errors=(_conflict(), _UNAVAILABLE),
        cli=Cli("disable", "drives off; measured poses keep flowing"),
    ),
    Command(
        "stop", "/v1/stop", "Controlled stop at the acceleration limits, then hold",
        errors=(_conflict("not_enabled", "fault_latched", "not_connected"), _UNAVAILABLE),
        cli=Cli("stop", "controlled stop, then hold"),
    ),
    Command(
        "reset", "/v1/reset", "Clear a latched fault; the drives stay off",
        errors=(_conflict("not_connected", "superseded"), _UNAVAILABLE),
        cli=Cli("reset", "clear a latched fault"),
    ),
)
by_name(COMMANDS)  # one name each, checked at import
