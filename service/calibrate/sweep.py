"""The active calibration as a state machine fed one STATE at a time: readings in, the next SETPOINT out.

Pure (no I/O, no clock: the time since the last STATE is an argument), so that the rules that keep the robot safe
are testable on their own: the command starts where the drives are, moves one drive at a time, never faster than
the configured speed, and only to the planned angles.

Each *leg* takes one drive to one angle: **ramp** the command there at the speed limit, **settle** (at least
``settle_time``, then until two successive windows of readings agree), and at a station **sample** (average
``samples`` readings). The legs: every drive in turn to the safe start; then, drive by drive, each station in
ascending order and back to the start.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

from service.calibrate.fit import Station
from service.calibrate.plan import SweepPlan

__all__ = ["Leg", "Sweep", "SweepError", "SweepSettings"]


class SweepError(RuntimeError):
    """A drive did not do what it was told; ``drive`` (0-based) and ``angle`` (rad) say where."""

    def __init__(self, drive: int, angle: float, reason: str) -> None:
        self.drive = drive
        self.angle = angle
        super().__init__(f"drive {drive} at {math.degrees(angle):.2f}°: {reason}")


@dataclass(frozen=True, slots=True)
class SweepSettings:
    """How the active calibration moves and measures (SI).

    Attributes:
        speed: rad/s, the ramp speed of the one drive that moves.
        settle_time: s, the least time to wait at an angle before the readings count.
        settle_window: readings per window of the settling test.
        settle_tolerance: counts, how far the means of two successive windows may differ for "settled".
        settle_timeout: s, a drive not settled by then is an error.
        samples: readings averaged at each station.
        max_dt: s, the longest step of time one STATE may move the ramp by (a late STATE must not make a jump).
    """

    speed: float = math.radians(10.0)
    settle_time: float = 0.3
    settle_window: int = 20
    settle_tolerance: float = 1.0
    settle_timeout: float = 5.0
    samples: int = 100
    max_dt: float = 0.05

    def __post_init__(self) -> None:
        for name in ("speed", "settle_tolerance", "settle_timeout", "max_dt"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and positive, got {value!r}")
        if not (math.isfinite(self.settle_time) and self.settle_time >= 0.0):
            raise ValueError(f"settle_time must be finite and >= 0, got {self.settle_time!r}")
        for name in ("settle_window", "samples"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")


@dataclass(frozen=True, slots=True)
class Leg:
    """One drive to one angle (rad); ``measure``: a station (sampled) rather than the way back to the start."""

    drive: int
    target: float
    measure: bool


class Sweep:
    """The route of `SweepPlan`, tick by tick.

    Args:
        plan: the safe start and every drive's stations.
        current: (6,) rad, where the drives are now (the first command: the drives hold there when enabled).
        settings: speeds and settling.

    Raises:
        ValueError: ``current`` is not one angle per drive.
    """

    def __init__(self, plan: SweepPlan, current: Sequence[float], settings: SweepSettings) -> None:
        if len(current) != len(plan.start):
            raise ValueError(f"current must have {len(plan.start)} angles, got {len(current)}")
        self.settings = settings
        self._command = [float(a) for a in current]
        legs = [Leg(d, plan.start[d], False) for d in range(len(plan.start))]
        for d, stations in enumerate(plan.stations):
            legs += [Leg(d, a, True) for a in stations]
            legs.append(Leg(d, plan.start[d], False))
        self.total = len(legs)
        self._legs = deque(legs)
        self._phase = "ramp"
        self._elapsed = 0.0
        self._window: deque[int] = deque(maxlen=2 * settings.settle_window)
        self._readings: list[int] = []
        self._stations: list[list[Station]] = [[] for _ in plan.start]

    @property
    def done(self) -> bool:
        """Every leg is over."""
        return not self._legs

    @property
    def leg(self) -> Leg | None:
        """The leg under way (None when done)."""
        return self._legs[0] if self._legs else None

    @property
    def phase(self) -> str:
        """``"ramp"``, ``"settle"``, ``"sample"``, or ``"done"``."""
        return self._phase if self._legs else "done"

    @property
    def command(self) -> tuple[float, ...]:
        """(6,) rad, the SETPOINT of the last tick."""
        return tuple(self._command)

    def stations(self, drive: int) -> tuple[Station, ...]:
        """The stations of ``drive`` measured so far, in the order visited."""
        return tuple(self._stations[drive])

    def tick(self, counts: Sequence[int], dt: float) -> tuple[float, ...]:
        """Take one STATE's readings and return the SETPOINT that answers it.

        Args:
            counts: the STATE's six ADC readings.
            dt: s since the previous STATE (clipped to ``[0, max_dt]``).

        Returns:
            (6,) rad, the drive angles to command.

        Raises:
            SweepError: the moving drive did not settle within ``settle_timeout``.
        """
        s = self.settings
        dt = min(max(dt, 0.0), s.max_dt)
        if not self._legs:
            return tuple(self._command)
        leg = self._legs[0]
        d = leg.drive
        if self._phase == "ramp":
            gap = leg.target - self._command[d]
            step = s.speed * dt
            if abs(gap) <= step:
                self._command[d] = leg.target
                self._phase, self._elapsed = "settle", 0.0
                self._window.clear()
            else:
                self._command[d] += math.copysign(step, gap)
        elif self._phase == "settle":
            self._elapsed += dt
            self._window.append(int(counts[d]))
            if self._elapsed >= s.settle_time and self._settled():
                if leg.measure:
                    self._phase, self._readings = "sample", []
                else:
                    self._next_leg()
            elif self._elapsed > s.settle_timeout:
                raise SweepError(d, leg.target, (
                    f"did not settle within {s.settle_timeout:g} s (readings still moving: stalled, hunting, "
                    "or the pot is loose)"))
        else:  # sample
            self._readings.append(int(counts[d]))
            if len(self._readings) >= s.samples:
                self._stations[d].append(Station(leg.target, tuple(self._readings)))
                self._next_leg()
        return tuple(self._command)

    def _settled(self) -> bool:
        w = self.settings.settle_window
        if len(self._window) < 2 * w:
            return False
        values = list(self._window)
        before, after = sum(values[:w]) / w, sum(values[w:]) / w
        return abs(after - before) <= self.settings.settle_tolerance

    def _next_leg(self) -> None:
        self._legs.popleft()
        self._phase, self._elapsed = "ramp", 0.0
