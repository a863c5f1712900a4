"""The daemon's errors as the REST API answers them: one table from exception to `Refusal`, so that REST clients
see one shape per cause, whichever process the routes run in.

Controller refusals (wrong mode) are 409, a control core that does not answer is 503, a goal or pose the robot
cannot do is 422. Anything else is no refusal: it stays what it is, a 500 (`service.api.errors`).

Runs where the controller is (it imports the classes it maps, and with them numpy): in the daemon, answering its
HTTP process, and in one-process mode. Every value in a refusal is made plain (`plain`): a numpy number in one
would be unpickled in the HTTP process, loading numpy there.

`STATUSES` names every code the table gives, with its status: what a command's declared refusals
(`service.commands.Refusals`) are checked against.
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping
from typing import Any, get_args

from kinematics import ForwardKinematicsDiverged, UnreachablePose
from service.api.contract import Refusal
from service.model import ControllerError, CoreUnavailable, FaultLatched, NotConnected, NotEnabled, Superseded
from service.trajectory.errors import GoalTooFast, InvalidGoal, PathRefused, RefusalCause

__all__ = ["STATUSES", "plain", "refusal"]

_DURATION_DIGITS = 6  # durations [s] and fractions of a path rounded to 1e-6
# Most specific first: a subclass of NotEnabled must not be reported as its parent's code by accident.
_CONTROLLER_CODES: tuple[tuple[type[ControllerError], str], ...] = (
    (NotConnected, "not_connected"),
    (NotEnabled, "not_enabled"),
    (FaultLatched, "fault_latched"),
    (Superseded, "superseded"),
)


STATUSES: dict[str, int] = {
    **{code: 409 for _, code in _CONTROLLER_CODES},
    "controller_error": 409,
    "core_unavailable": 503,
    **{code: 422 for code in get_args(RefusalCause)},  # PathRefused's
    "too_fast": 422,
    "invalid_goal": 422,
    "fk_diverged": 422,
}
"""Every ``error`` code `refusal` gives, and its HTTP status."""


def plain(value: Any) -> Any:
    """``value`` as plain Python data: numbers (numpy's too) as int or float, mappings as dicts, sequences as
    lists; anything else as its str, so that a refusal is never lost to one odd field.
    """
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    return str(value)


def _detail(error: str, **fields: Any) -> dict[str, Any]:
    detail: dict[str, Any] = plain({"error": error, **fields})
    return detail


def refusal(exc: BaseException) -> Refusal | None:
    """The REST answer to ``exc``, or None if it is no refusal (a bug: the 500 it becomes names it).

    Args:
        exc: what the controller, the planner or the kinematics raised.

    Returns:
        A `Refusal` holding plain data only, its ``detail`` key for key the body the API has always sent.
    """
    if isinstance(exc, Refusal):
        return exc
    if isinstance(exc, CoreUnavailable):  # before ControllerError, its base
        return Refusal(503, _detail("core_unavailable", message=str(exc)))
    if isinstance(exc, ControllerError):
        code = next((c for cls, c in _CONTROLLER_CODES if isinstance(exc, cls)), "controller_error")
        return Refusal(409, _detail(code, message=str(exc) or type(exc).__name__))
    if isinstance(exc, PathRefused):
        # `at` to 1e-6 of the path, as the API rounds what it gives: 0.212414, not 0.21241367689912555.
        return Refusal(422, _detail(**{**exc.detail(), "at": round(exc.at, _DURATION_DIGITS), "message": str(exc)}))
    if isinstance(exc, GoalTooFast):
        # Rounded as every duration the API gives (1e-6 s): the planner's 0.30000000000000004 s is 0.3 s.
        minimum = None if exc.minimum is None else round(exc.minimum, _DURATION_DIGITS)
        return Refusal(422, _detail("too_fast", limit=exc.limit, minimum_duration=minimum, message=str(exc)))
    if isinstance(exc, InvalidGoal):
        return Refusal(422, _detail("invalid_goal", field=exc.field, message=str(exc)))
    if isinstance(exc, UnreachablePose):
        return Refusal(422, _detail("unreachable", arms=[int(a) for a in exc.arms], reasons=list(exc.reasons),
                                    message=str(exc)))
    if isinstance(exc, ForwardKinematicsDiverged):
        return Refusal(422, _detail("fk_diverged", message=f"forward kinematics did not converge: {exc}"))
    return None
