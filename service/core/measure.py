"""The measured side of a tick: the pots' counts → calibrated drive angles at every STATE, and the forward
kinematics of the latest angles only when something asks for the pose (a snapshot, an enable): FK was most of a
tick's cost, and the safety checks need the angles alone.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

from kinematics import ForwardKinematicsDiverged, Geometry, forward
from service.calibration import Calibration
from service.model import FKInfo, PoseReading

__all__ = ["Measurer"]

log = logging.getLogger("service.controller")


class Measurer:
    """The latest calibrated drive angles, and their pose once solved.

    Args:
        geometry: the robot, for FK.
        calibration: the pots' offsets and gains.
    """

    def __init__(self, geometry: Geometry, calibration: Calibration) -> None:
        self.geometry = geometry
        self.calibration = calibration
        self.angles: tuple[float, ...] | None = None  # rad, calibrated, even when FK fails
        self._reading: PoseReading | None = None
        self.fk: FKInfo | None = None
        self._stale = False  # `angles` are newer than `_reading`
        self._seed = geometry.home

    def update(self, adc: Sequence[int]) -> tuple[float, ...]:
        """A STATE's counts; returns the calibrated angles (rad)."""
        self.angles = angles = self.calibration.angles_from_reading(adc)
        self._stale = True
        return angles

    def clear(self) -> None:
        """The link is gone: nothing is measured until the next STATE."""
        self.angles = self._reading = self.fk = None
        self._stale = False

    def reading(self) -> PoseReading | None:
        """The measured pose and drive angles, FK solved here the first time they are asked for since the last
        STATE (None: no angles yet, or FK found no pose for them)."""
        if self._stale:
            self._stale = False
            self._solve()
        return self._reading

    def _solve(self) -> None:
        angles = self.angles
        if angles is None:
            return
        try:
            fk = forward(self.geometry, angles, seed=self._seed)
        except ForwardKinematicsDiverged:
            try:
                fk = forward(self.geometry, angles, seed=self.geometry.home)
            except ForwardKinematicsDiverged as exc:
                if self._reading is not None:  # once per lapse, not every tick
                    log.warning("forward kinematics failed for the measured drive angles: %s", exc)
                self._reading = self.fk = None
                return
        self._seed = fk.pose
        self._reading = PoseReading(fk.pose, angles)
        self.fk = FKInfo(fk.iterations, fk.residual)
