"""The exceptions of the kinematics package: one root, one subclass per cause."""

from __future__ import annotations

__all__ = ["ForwardKinematicsDiverged", "GeometryError", "KinematicsError", "PoseError", "UnreachablePose"]


class KinematicsError(Exception):
    """Root of every error raised by :mod:`kinematics`."""


class GeometryError(KinematicsError, ValueError):
    """A geometry file or mapping is unreadable or invalid; the message names the offending key.

    Attributes
    ----------
    key : str or None
        The dotted key that is wrong (``"geometry.rod_length"``), or None when the whole file is at fault.
    """

    def __init__(self, message: str, key: str | None = None) -> None:
        super().__init__(message)
        self.key = key


class PoseError(KinematicsError, ValueError):
    """A pose, joint or drive-angle argument has the wrong shape, is not finite, or is not a rotation."""


class UnreachablePose(KinematicsError, ValueError):
    """At least one arm cannot reach its platform joint, or would need a drive angle outside the limits.

    Attributes
    ----------
    arms : tuple of int
        The offending arms, **0-based** (arm 0 is the first entry of every per-arm array).
    reasons : tuple of str
        One human-readable reason per entry of ``arms``, naming the arm (0-based) and the cause, e.g.
        ``"arm 3: rod too short (needs 152.1 mm from crank tip circle, has 140.0 mm)"``.
    """

    def __init__(self, arms: tuple[int, ...], reasons: tuple[str, ...]) -> None:
        super().__init__("unreachable pose: " + "; ".join(reasons))
        self.arms = arms
        self.reasons = reasons


class ForwardKinematicsDiverged(KinematicsError):
    """Forward kinematics did not converge, or converged too far from its seed (another assembly mode).

    Attributes
    ----------
    iterations : int
        Newton iterations spent before giving up.
    residual : float
        Largest rod-length error in metres at the last iterate.
    """

    def __init__(self, message: str, iterations: int, residual: float) -> None:
        super().__init__(message)
        self.iterations = iterations
        self.residual = residual
