"""Goals from outside, as poses: validation of their numbers (`pose_from_xyzrpy`) and relative moves
(`compose_relative`).

A goal's numbers that are not finite are refused here as `InvalidGoal` naming the field (``"goal.pitch"``);
`service.trajectory.planner` uses the same check on the start pose and twist.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinematics import Pose, PoseError
from service.trajectory.errors import InvalidGoal

__all__ = ["compose_relative", "pose_from_xyzrpy"]

FloatArray = NDArray[np.float64]

_POSE_FIELDS = ("x", "y", "z", "roll", "pitch", "yaw")


def _finite(values: ArrayLike, names: Sequence[str], prefix: str) -> FloatArray:
    array = np.asarray(values, dtype=np.float64).reshape(-1)
    for name, value in zip(names, array.tolist(), strict=True):
        if not math.isfinite(value):
            raise InvalidGoal(f"{prefix}.{name}", value)
    return array


def pose_from_xyzrpy(xyzrpy: ArrayLike, *, name: str = "goal") -> Pose:
    """Pose from ``[x, y, z, roll, pitch, yaw]`` (6,), metres and radians, for goals from outside.

    Raises
    ------
    InvalidGoal
        Not 6 numbers, or a NaN or infinite component, naming it (``"goal.pitch"``).
    """
    try:
        raw = np.asarray(xyzrpy, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidGoal(name, xyzrpy, "must be 6 numbers: x, y, z, roll, pitch, yaw") from exc
    if raw.shape != (6,):
        raise InvalidGoal(name, xyzrpy, "must be 6 numbers: x, y, z, roll, pitch, yaw")
    values = _finite(raw, _POSE_FIELDS, name).tolist()
    return Pose.from_xyzrpy(*values)


def _check_pose(pose: Pose, prefix: str) -> FloatArray:
    return _finite(pose.xyzrpy(), _POSE_FIELDS, prefix)


def compose_relative(current_goal: Pose, delta_xyzrpy: ArrayLike) -> Pose:
    """The goal of a ``relative: true`` move: ``delta_xyzrpy`` (6,) applied to ``current_goal``.

    Translation adds in the base frame: p = p_current + (dx, dy, dz) (metres). Rotation composes on the
    left, in the base frame: R = R_delta·R_current with R_delta = Rz(dyaw)·Ry(dpitch)·Rx(droll) (radians),
    i.e. the delta turns the platform about the fixed base axes. For a delta about one axis only this adds
    to the matching angle when the current orientation is level; in general the new roll/pitch/yaw are not
    the sums.

    Raises
    ------
    InvalidGoal
        ``delta_xyzrpy`` is not 6 finite numbers, or its position added to the goal's overflows (the field is
        named, e.g. ``"delta.pitch"``, ``"delta.x"``).
    """
    delta = pose_from_xyzrpy(delta_xyzrpy, name="delta")
    r_delta = delta.rotation
    # Two finite positions can add up to infinity (1e308 + 1e308): that is the delta's fault, named as such.
    with np.errstate(over="ignore"):
        position = current_goal.position + delta.position
    for name, value in zip(_POSE_FIELDS[:3], position.tolist(), strict=True):
        if not math.isfinite(value):
            raise InvalidGoal(f"delta.{name}", float(delta.position[_POSE_FIELDS.index(name)]),
                              "too large: the goal's position overflows")
    try:
        return Pose.from_rotation_matrix(position, r_delta @ current_goal.rotation)
    except PoseError as exc:  # rounding past what a rotation allows; the delta is what made it
        raise InvalidGoal("delta", list(delta_xyzrpy) if isinstance(delta_xyzrpy, Sequence) else delta_xyzrpy,
                          str(exc)) from exc
