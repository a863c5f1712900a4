"""The exceptions of the kinematics package: one root, one subclass per cause."""

from __future__ import annotations

import math

__all__ = [
    "ForwardKinematicsDiverged",
    "GeometryError",
    "KinematicsError",
    "PoseError",
    "UnreachablePose",
    "format_apart",
]

# Fixed-point up to this magnitude; beyond it, significant digits, so that 1e305 mm is not 306 characters long.
_FIXED_BELOW = 1e6


def format_apart(a: float, b: float, *, decimals: int = 1) -> tuple[str, str]:
    """``a`` and ``b`` as text with just enough digits to tell them apart, for messages comparing two numbers.

    A refusal reading "needs 140.0 mm, has 140.0 mm" contradicts itself; this gives "140.03" and "140.00".

    Parameters
    ----------
    a, b : float
        The two numbers the message compares.
    decimals : int
        The fewest decimals to show (fixed-point, for magnitudes below 1e6; significant digits above).

    Returns
    -------
    tuple of str
        Both formatted alike; they differ unless ``a == b`` (or they differ only past 12 decimals / 17 digits).
    """
    if max(abs(a), abs(b)) < _FIXED_BELOW or not (math.isfinite(a) and math.isfinite(b)):
        for digits in range(decimals, 13):
            text = f"{a:.{digits}f}", f"{b:.{digits}f}"
            if text[0] != text[1]:
                break
        return text
    for digits in range(4, 18):
        text = f"{a:.{digits}g}", f"{b:.{digits}g}"
        if text[0] != text[1]:
            break
    return text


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
