"""The line through one drive's readings, and whether a set of six may be written: pure functions, no I/O.

A potentiometer read by the ADC is ``counts = offset + gain * angle`` plus noise. Each drive is measured at a few
*stations* (known angles), many readings at each; the fit is least squares over every reading (`numpy.polyfit`).
What the fit is judged by, all as angles so that channels of different gains compare:

- **residual**: the rms of every reading about the line. Noise, a hand that did not hold still, a drive that had not
  settled. It is what the calibration cannot do better than.
- **linearity** (deviation): the largest distance of a station's mean reading from the line. A pot whose track is not
  linear, backlash, a station reached against a stop.
- **usable range**: the angles whose reading lies inside the ADC's range. Past it the pot saturates and the angle
  cannot be known; the robot's drive limits must lie inside it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from service.calibration import CHANNELS, Calibration

__all__ = [
    "ChannelFit",
    "Criteria",
    "FitError",
    "Problem",
    "Station",
    "Verdict",
    "calibration_from_fits",
    "fit_channel",
    "judge",
]


class FitError(ValueError):
    """A drive's readings cannot be fitted at all; ``drive`` names it (0-based), the message says why."""

    def __init__(self, drive: int, reason: str) -> None:
        self.drive = drive
        self.reason = reason
        super().__init__(f"drive {drive}: {reason}")


@dataclass(frozen=True, slots=True)
class Station:
    """One known angle of one drive and the readings taken there.

    Attributes:
        angle: rad, the drive angle (commanded and settled, or given by the jig).
        readings: ADC counts, one per STATE.
    """

    angle: float
    readings: tuple[int, ...]


@dataclass(frozen=True, slots=True)
class ChannelFit:
    """The fitted line of one drive and how good it is (angles in radians).

    Attributes:
        drive: 0-based drive index.
        offset: counts at angle 0.
        gain: counts per radian, sign included.
        residual: rad, rms of every reading about the line, as an angle (``inf`` when the gain is 0).
        residual_counts: the same in counts.
        deviation: rad, the largest distance of a station's mean from the line (linearity).
        usable: (low, high) rad, the angles whose reading lies inside ``0 .. full_scale``.
        measured: (low, high) rad, the lowest and highest station.
        stations: how many stations had readings.
        readings: readings used in the fit.
        saturated: readings left out because they sat at 0 or full scale (the pot's end, not its line).
    """

    drive: int
    offset: float
    gain: float
    residual: float
    residual_counts: float
    deviation: float
    usable: tuple[float, float]
    measured: tuple[float, float]
    stations: int
    readings: int
    saturated: int


def fit_channel(drive: int, stations: Sequence[Station], full_scale: int) -> ChannelFit:
    """Least-squares line through every reading of one drive.

    Args:
        drive: 0-based drive index (for the result and the errors).
        stations: the stations measured, any order; at least two distinct angles with unsaturated readings.
        full_scale: largest ADC reading (4095 for 12 bits); readings at 0 or at it are left out.

    Returns:
        The fit and its figures of merit.

    Raises:
        FitError: fewer than two distinct angles with usable readings.
    """
    angles: list[float] = []
    counts: list[int] = []
    kept: list[tuple[float, float]] = []  # (angle, mean reading) per station that has unsaturated readings
    saturated = 0
    for station in stations:
        good = [c for c in station.readings if 0 < c < full_scale]
        saturated += len(station.readings) - len(good)
        if good:
            angles.extend([station.angle] * len(good))
            counts.extend(good)
            kept.append((station.angle, float(np.mean(good))))
    distinct = {a for a, _ in kept}
    if len(distinct) < 2:
        detail = f" ({saturated} readings left out as saturated, at 0 or full scale)" if saturated else ""
        raise FitError(drive, f"needs readings at two different angles at least, got {len(distinct)}{detail}")
    x = np.asarray(angles, dtype=np.float64)
    y = np.asarray(counts, dtype=np.float64)
    gain, offset = (float(v) for v in np.polyfit(x, y, 1))
    residual_counts = float(np.sqrt(np.mean((y - (offset + gain * x)) ** 2)))
    worst_counts = max(abs(mean - (offset + gain * a)) for a, mean in kept)
    if gain == 0.0:
        residual = deviation = math.inf
        usable = (-math.inf, math.inf) if 0.0 < offset < full_scale else (0.0, 0.0)
    else:
        residual = residual_counts / abs(gain)
        deviation = worst_counts / abs(gain)
        ends = sorted(((0.0 - offset) / gain, (full_scale - offset) / gain))
        usable = (ends[0], ends[1])
    return ChannelFit(
        drive=drive, offset=offset, gain=gain, residual=residual, residual_counts=residual_counts,
        deviation=deviation, usable=usable, measured=(min(distinct), max(distinct)), stations=len(kept),
        readings=len(counts), saturated=saturated,
    )


@dataclass(frozen=True, slots=True)
class Criteria:
    """What a fit must meet to be written (SI: radians, counts per radian).

    Attributes:
        max_residual: rad, bound on each drive's residual.
        max_deviation: rad, bound on each drive's linearity (largest station deviation).
        min_gain: counts/rad, the smallest believable |gain|: below it the pot is not turning with the drive.
        min_span: rad, the stations of a drive must span at least this (a line from two close points
            extrapolates its errors across the whole range).
        drive_limits: (low, high) rad, the range the robot may drive to: it must lie inside the usable range.
    """

    max_residual: float = math.radians(0.25)
    max_deviation: float = math.radians(0.5)
    min_gain: float = math.degrees(2.0)  # 2 counts per degree
    min_span: float = math.radians(30.0)
    drive_limits: tuple[float, float] = (math.radians(-80.0), math.radians(80.0))

    def __post_init__(self) -> None:
        for name in ("max_residual", "max_deviation", "min_gain", "min_span"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"Criteria.{name} must be finite and positive, got {value!r}")
        low, high = self.drive_limits
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ValueError(f"Criteria.drive_limits must be finite with low < high, got {self.drive_limits!r}")


@dataclass(frozen=True, slots=True)
class Problem:
    """Why one drive's fit may not be written.

    Attributes:
        drive: 0-based drive index.
        check: which check failed: ``"residual"``, ``"linearity"``, ``"gain"``, ``"span"``, ``"range"``.
        message: the sentence for the user, naming the drive, the value and the bound.
    """

    drive: int
    check: str
    message: str


@dataclass(frozen=True, slots=True)
class Verdict:
    """The decision on a set of fits: write it (``ok``) or not, and every reason not to."""

    problems: tuple[Problem, ...]

    @property
    def ok(self) -> bool:
        """True when no check failed."""
        return not self.problems


def _deg(rad: float) -> str:
    return f"{math.degrees(rad):.3f}°"


def judge(fits: Sequence[ChannelFit], criteria: Criteria) -> Verdict:
    """Decide whether the fits may become the calibration file.

    Args:
        fits: one per drive, in drive order, as many as the robot has drives.
        criteria: the bounds.

    Returns:
        The verdict, with one `Problem` per failed check of each drive (all of them, not just the first).

    Raises:
        ValueError: not one fit per drive, or not in drive order.
    """
    if [f.drive for f in fits] != list(range(CHANNELS)):
        raise ValueError(f"need one fit per drive 0..{CHANNELS - 1} in order, got drives {[f.drive for f in fits]}")
    problems: list[Problem] = []
    low, high = criteria.drive_limits
    for f in fits:
        d = f.drive
        if abs(f.gain) < criteria.min_gain:
            problems.append(Problem(d, "gain", (
                f"drive {d}: gain {math.radians(f.gain):.3f} counts/° is below {math.radians(criteria.min_gain):.3f}: "
                "the reading hardly changes with the angle (pot not connected, slipping on its shaft, or the "
                "drive did not move)")))
        if not f.residual <= criteria.max_residual:
            problems.append(Problem(d, "residual", (
                f"drive {d}: residual {_deg(f.residual)} ({f.residual_counts:.2f} counts rms) exceeds the bound "
                f"{_deg(criteria.max_residual)}")))
        if not f.deviation <= criteria.max_deviation:
            problems.append(Problem(d, "linearity", (
                f"drive {d}: a station lies {_deg(f.deviation)} off the line, more than the linearity bound "
                f"{_deg(criteria.max_deviation)}")))
        span = f.measured[1] - f.measured[0]
        if span < criteria.min_span:
            problems.append(Problem(d, "span", (
                f"drive {d}: the stations span {_deg(span)}, less than {_deg(criteria.min_span)}: too short a base "
                "to extrapolate the line over the drive's range")))
        # 0° too: the file stores the reading at 0°, which must be a reading the ADC can give.
        if not (f.usable[0] <= min(low, 0.0) and max(high, 0.0) <= f.usable[1]):
            problems.append(Problem(d, "range", (
                f"drive {d}: the pot reads inside the ADC range only from {_deg(f.usable[0])} to "
                f"{_deg(f.usable[1])}, not over the drive limits {_deg(low)} to {_deg(high)}: turn the pot on its "
                "shaft so that mid-travel is near 0°")))
    return Verdict(tuple(problems))


def calibration_from_fits(fits: Sequence[ChannelFit], adc_bits: int = 12) -> Calibration:
    """The `Calibration` the fits describe (what the daemon loads).

    Args:
        fits: one per drive, in drive order.
        adc_bits: the ADC's resolution (from the MCU's HELLO reply).

    Returns:
        The calibration.

    Raises:
        ValueError: not one fit per drive in order; CalibrationValueError: an offset outside the ADC range or a
            zero gain (a fit `judge` passes has neither).
    """
    if [f.drive for f in fits] != list(range(CHANNELS)):
        raise ValueError(f"need one fit per drive 0..{CHANNELS - 1} in order, got drives {[f.drive for f in fits]}")
    return Calibration(
        offset=np.array([f.offset for f in fits]), gain=np.array([f.gain for f in fits]), adc_bits=adc_bits
    )
