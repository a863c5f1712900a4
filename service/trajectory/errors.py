"""The errors raised while turning a goal into a trajectory: all are `TrajectoryError`, a `ValueError`.

The REST layer (`service.api.errors`) maps each to its refusal body; `PathRefused.detail` is that body's
``detail``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

from kinematics import format_apart

__all__ = ["GoalTooFast", "InvalidGoal", "InvalidLimits", "PathRefused", "RefusalCause", "TrajectoryError"]

RefusalCause = Literal["unreachable", "drive_limit", "singular"]


class TrajectoryError(ValueError):
    """Root of the errors raised while turning a goal into a trajectory."""


class InvalidLimits(TrajectoryError):
    """A motion limit in the configuration is unknown, not a number, not finite or not positive."""

    def __init__(self, key: str, value: object, why: str) -> None:
        super().__init__(f"motion limit {key!r} = {value!r}: {why}")
        self.key = key
        self.value = value


class InvalidGoal(TrajectoryError):
    """A goal (or start pose, twist, duration) component is NaN, infinite or otherwise unusable."""

    def __init__(self, field_name: str, value: object, why: str = "must be finite") -> None:
        super().__init__(f"{field_name} = {value!r}: {why}")
        self.field = field_name
        self.value = value


class GoalTooFast(TrajectoryError):
    """The requested duration is shorter than the fastest path that respects every limit.

    ``limit`` is the configuration key of the limit that binds (e.g. ``"linear_accel_mm_s2"``).
    """

    def __init__(self, limit: str, requested: float, minimum: float | None) -> None:
        if minimum is None:
            asked, fastest = format_apart(requested, requested, decimals=3)[0], ""
        else:
            # Apart: a request 0.3 s short of 0.3004 s must not read "0.300 s is too short (fastest 0.300 s)".
            asked, least = format_apart(requested, minimum, decimals=3)
            fastest = f" (fastest feasible {least} s)"
        super().__init__(f"duration {asked} s is too short{fastest}: {limit} binds")
        self.limit = limit
        self.requested = requested
        self.minimum = minimum


class PathRefused(TrajectoryError):
    """Some sample of the path fails the IK check; nothing moves.

    Attributes
    ----------
    error : "unreachable" | "drive_limit" | "singular"
    arms : 0-based indices of the arms at fault (empty for "singular")
    reasons : human-readable cause per arm, from `kinematics.UnreachablePose`, or the condition number
    at : fraction of the path (the path parameter, 0 at the start, 1 at the goal) of the first failing sample
    """

    def __init__(self, error: RefusalCause, arms: Sequence[int], reasons: Sequence[str], at: float) -> None:
        # Three decimals, unless that would read 0.000 for a sample just past the start.
        where = f"{at:.3f}" if at == 0.0 or abs(at) >= 5e-4 else f"{at:.1e}"
        super().__init__(f"path refused ({error}) at {where} of the path: {'; '.join(reasons)}")
        self.error: RefusalCause = error
        self.arms = tuple(int(a) for a in arms)
        self.reasons = tuple(reasons)
        self.at = float(at)

    def detail(self) -> dict[str, Any]:
        """The REST refusal body's ``detail`` (JSON-serialisable)."""
        return {"error": self.error, "arms": list(self.arms), "reasons": list(self.reasons), "at": self.at}
