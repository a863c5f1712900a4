"""The errors raised while turning a goal into a trajectory: all are `TrajectoryError`, a `ValueError`.

The REST layer (`service.api.errors`) maps each to its refusal body; `PathRefused.detail` is that body's
``detail``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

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
        fastest = "" if minimum is None else f" (fastest feasible {minimum:.3f} s)"
        super().__init__(f"duration {requested:.3f} s is too short{fastest}: {limit} binds")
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
        super().__init__(f"path refused ({error}) at {at:.3f} of the path: {'; '.join(reasons)}")
        self.error: RefusalCause = error
        self.arms = tuple(int(a) for a in arms)
        self.reasons = tuple(reasons)
        self.at = float(at)

    def detail(self) -> dict[str, Any]:
        """The REST refusal body's ``detail`` (JSON-serialisable)."""
        return {"error": self.error, "arms": list(self.arms), "reasons": list(self.reasons), "at": self.at}
