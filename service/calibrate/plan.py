"""Where each drive is taken during an active calibration: its stations, inside the drive limits and reachable.

Pure: the robot's geometry in, angles (radians) out. One drive moves at a time while the other five hold the safe
start; with the rods attached, the platform then follows that one crank, so how far the crank may go is set by
forward kinematics (a pose must exist for every angle on the way), not by the drive limits alone.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from kinematics import ForwardKinematicsDiverged, Geometry, Pose, condition_number, forward

__all__ = ["PlanError", "SweepPlan", "plan_sweep", "reachable_span"]

_SCAN_STEP = math.radians(1.0)  # FK seeded from the previous step: small enough to stay on one assembly mode


class PlanError(ValueError):
    """No sweep can be planned for a drive; ``drive`` names it (0-based)."""

    def __init__(self, drive: int, reason: str) -> None:
        self.drive = drive
        super().__init__(f"drive {drive}: {reason}")


@dataclass(frozen=True, slots=True)
class SweepPlan:
    """The active calibration's route, radians.

    Attributes:
        start: (6,) the safe start every drive returns to (the home pose's drive angles).
        stations: per drive, its stations in ascending order (each visited once, approached from below so that
            backlash is taken up the same way at every station).
    """

    start: tuple[float, ...]
    stations: tuple[tuple[float, ...], ...]


def reachable_span(
    geometry: Geometry, drive: int, start: Sequence[float], max_condition: float, step: float = _SCAN_STEP
) -> tuple[float, float]:
    """How far one drive may turn, the others held at ``start``, with a platform pose at every angle on the way.

    Walks out from ``start[drive]`` in each direction, within the drive limits, in steps of ``step``, each forward
    kinematics solve seeded by the last; stops before the first angle without a pose or with a Jacobian condition
    number above ``max_condition`` (near a singularity the rods would bind).

    Args:
        geometry: the robot.
        drive: 0-based drive index.
        start: (6,) rad, the drive angles of the safe start (a pose must exist there).
        max_condition: largest Jacobian condition number allowed.
        step: rad, the scan's step.

    Returns:
        (low, high) rad.

    Raises:
        PlanError: the start itself has no pose.
    """
    angles = np.array(start, dtype=np.float64)
    try:
        home = forward(geometry, angles, geometry.home).pose
    except ForwardKinematicsDiverged as exc:
        raise PlanError(drive, f"the safe start has no platform pose: {exc}") from exc
    low_limit, high_limit = (float(v) for v in geometry.drive_limits)
    ends = []
    for direction, limit in ((-1.0, low_limit), (1.0, high_limit)):
        seed: Pose = home
        reached = float(angles[drive])
        while True:
            nxt = reached + direction * step
            if (nxt - limit) * direction > 0.0:
                nxt = limit
            if nxt == reached:
                break
            probe = angles.copy()
            probe[drive] = nxt
            try:
                seed = forward(geometry, probe, seed).pose
            except ForwardKinematicsDiverged:
                break
            if not condition_number(geometry, seed) <= max_condition:
                break
            reached = nxt
        ends.append(reached)
    return ends[0], ends[1]


def plan_sweep(
    geometry: Geometry, points: int, margin: float, *, max_condition: float = 100.0, rods_attached: bool = True,
    span: float | None = None,
) -> SweepPlan:
    """The stations of every drive: ``points`` evenly spaced, ``margin`` inside the reachable range.

    Args:
        geometry: the robot (drive limits, home pose).
        points: stations per drive, at least 2.
        margin: rad, kept clear of each end of the range.
        max_condition: as `reachable_span`.
        rods_attached: False when the rods are off the cranks: then only the drive limits bound the sweep.
        span: rad, if given, the stations cover at most this much, centred on the start.

    Returns:
        The plan; the safe start is the home pose's drive angles.

    Raises:
        ValueError: ``points`` below 2 or a negative ``margin``; PlanError: a drive's range minus the margins is empty.
    """
    from kinematics import inverse  # the home pose's drive angles

    if points < 2:
        raise ValueError(f"points must be at least 2, got {points}")
    if not margin >= 0.0:
        raise ValueError(f"margin must be >= 0, got {margin!r}")
    start = tuple(float(a) for a in inverse(geometry, geometry.home).drive_angles)
    low_limit, high_limit = (float(v) for v in geometry.drive_limits)
    stations = []
    for drive in range(len(start)):
        if rods_attached:
            low, high = reachable_span(geometry, drive, start, max_condition)
        else:
            low, high = low_limit, high_limit
        low, high = low + margin, high - margin
        if span is not None:
            low, high = max(low, start[drive] - span / 2), min(high, start[drive] + span / 2)
        if not low < high:
            raise PlanError(drive, f"no room to sweep: {math.degrees(low):.1f}° to {math.degrees(high):.1f}° "
                                   "once the margins are taken off the reachable range")
        stations.append(tuple(float(a) for a in np.linspace(low, high, points)))
    return SweepPlan(start, tuple(stations))
