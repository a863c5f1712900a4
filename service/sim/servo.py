"""The drives of the simulated STM32: rate- and acceleration-limited servos with hard stops.

Each drive is a position loop with a first-order law, ``v_cmd = (target - angle) / time_constant``,
whose commanded speed is clipped to `max_rate` and whose actual speed may change by at most `max_accel`:
a second-order system (state: angle and speed). With the defaults the acceleration limit is above
``max_rate / time_constant``, so a drive arriving at full speed can still follow the first-order
deceleration and does not overshoot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["ServoBank", "ServoParams"]

# Integration step: small against the 20 ms time constant, so the explicit update is accurate to well under
# 1 % and stays stable for any dt the caller hands in.
_MAX_SUBSTEP_S = 2.5e-4


@dataclass(frozen=True, slots=True)
class ServoParams:
    """Servo characteristics, SI.

    Attributes:
        max_rate: rad/s, speed limit (default 360°/s).
        max_accel: rad/s², acceleration limit (default 20000°/s²).
        time_constant: s, of the position loop's small-signal first-order response (default 20 ms).
        limit: rad, hard stops at ±limit (default 95°).
    """

    max_rate: float = math.radians(360.0)
    max_accel: float = math.radians(20000.0)
    time_constant: float = 0.020
    limit: float = math.radians(95.0)

    def __post_init__(self) -> None:
        for name in ("max_rate", "max_accel", "time_constant", "limit"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"ServoParams.{name} must be finite and positive, got {value!r}")


class ServoBank:
    """N drives moving together under one clock (mutable device state, not thread-safe).

    Args:
        count: number of drives.
        params: shared servo characteristics.
        initial_angles: (count,) rad, where the drives start (default 0); clipped to the hard stops.
    """

    def __init__(
        self, count: int = 6, params: ServoParams | None = None, initial_angles: npt.ArrayLike | None = None
    ) -> None:
        self.params = params or ServoParams()
        start = np.zeros(count) if initial_angles is None else np.array(initial_angles, dtype=np.float64)
        if start.shape != (count,):
            raise ValueError(f"initial_angles must have shape ({count},), got {start.shape}")
        self._angle = np.clip(start, -self.params.limit, self.params.limit)
        self._speed = np.zeros(count)
        self._target = self._angle.copy()
        self._powered = np.zeros(count, dtype=bool)
        self._stalled = np.zeros(count, dtype=bool)

    @property
    def angles(self) -> npt.NDArray[np.float64]:
        """(N,) rad, the drives' true angles (a copy)."""
        return self._angle.copy()

    @property
    def speeds(self) -> npt.NDArray[np.float64]:
        """(N,) rad/s, the drives' true speeds (a copy)."""
        return self._speed.copy()

    @property
    def targets(self) -> npt.NDArray[np.float64]:
        """(N,) rad, the targets the drives follow."""
        return self._target.copy()

    def set_targets(self, targets: npt.ArrayLike) -> None:
        """Set the targets, (N,) rad. A target past a hard stop drives the crank into the stop."""
        t = np.asarray(targets, dtype=np.float64)
        if t.shape != self._target.shape:
            raise ValueError(f"targets must have shape {self._target.shape}, got {t.shape}")
        self._target = t.copy()

    def power(self, on: bool) -> None:
        """Power all drives on or off. Powered off, they go limp: they stop and hold where they are."""
        self._powered[:] = on
        if not on:
            self._speed[:] = 0.0
        # Re-powered drives hold their position until told otherwise, rather than leaping to a stale target.
        self._target = self._angle.copy()

    def stall(self, drive: int, stalled: bool = True) -> None:
        """Jam one drive (0-based): it stops where it is and ignores its target until un-stalled."""
        self._stalled[drive] = stalled
        if stalled:
            self._speed[drive] = 0.0

    @property
    def stalled(self) -> npt.NDArray[np.bool_]:
        return self._stalled.copy()

    def step(self, dt: float) -> None:
        """Advance the drives by `dt` seconds (simulated time; any size, integrated in small substeps)."""
        if dt < 0.0:
            raise ValueError(f"dt must not be negative, got {dt!r}")
        if dt == 0.0:
            return
        moving = self._powered & ~self._stalled
        if not moving.any():
            return
        p = self.params
        n = max(1, math.ceil(dt / _MAX_SUBSTEP_S))
        h = dt / n
        dv_max = p.max_accel * h
        for _ in range(n):
            v_cmd = np.clip((self._target - self._angle) / p.time_constant, -p.max_rate, p.max_rate)
            dv = np.clip(v_cmd - self._speed, -dv_max, dv_max)
            speed = np.where(moving, self._speed + dv, 0.0)
            angle = self._angle + speed * h
            # Hard stops: the crank hits the end and stops dead.
            hit = np.abs(angle) > p.limit
            angle = np.clip(angle, -p.limit, p.limit)
            speed[hit] = 0.0
            self._angle, self._speed = angle, speed
