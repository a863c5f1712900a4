"""Active calibration: drives on at a slow speed, each drive in turn through its stations, readings averaged.

The decisions are `Sweep`'s (pure); this runs it against the MCU: one SETPOINT answers each STATE, as the
protocol wants while the drives are on, and the drives go off again however it ends (`McuConnection.close`).
"""

from __future__ import annotations

import math
from collections.abc import Awaitable, Callable, Sequence

import numpy as np

from protocol import Setpoint
from service.calibrate.connection import McuConnection
from service.calibrate.errors import Aborted, LinkFailed, StartRefused
from service.calibrate.fit import Station
from service.calibrate.plan import SweepPlan
from service.calibrate.sweep import Sweep, SweepSettings
from service.calibration import Calibration

__all__ = ["estimate_angles", "run_active"]

# How far past its drive limits the old calibration may place a drive before its estimate is not trusted as the
# place to start the ramp from: a few degrees of an old calibration's error, not a pot on the wrong channel.
_START_TOLERANCE = math.radians(3.0)


def estimate_angles(
    counts: Sequence[float], calibration: Calibration, drive_limits: tuple[float, float]
) -> tuple[float, ...]:
    """Where the drives are, by the calibration in use so far: the first SETPOINT holds them there.

    Args:
        counts: (6,) mean readings, counts.
        calibration: the current calibration (a rough one is enough).
        drive_limits: (low, high) rad.

    Returns:
        (6,) rad.

    Raises:
        StartRefused: a drive reads outside its limits by more than a few degrees: the current calibration is far
            off (or a pot is miswired), and a ramp starting there could start with a jump.
    """
    angles = tuple(float(a) for a in calibration.angles_from_counts(np.asarray(counts, dtype=np.float64)))
    low, high = drive_limits
    for d, a in enumerate(angles):
        if not low - _START_TOLERANCE <= a <= high + _START_TOLERANCE:
            raise StartRefused(
                f"drive {d} reads {counts[d]:.0f} counts, which the current calibration puts at "
                f"{math.degrees(a):.1f}°, "
                f"outside the drive limits {math.degrees(low):.0f}° to {math.degrees(high):.0f}°: the current "
                "calibration is too far off to enable the drives from here. Run `hexapod calibrate --passive` "
                "first (drives off, a jig), or check that pot's wiring."
            )
    return angles


async def run_active(
    conn: McuConnection,
    plan: SweepPlan,
    calibration: Calibration,
    drive_limits: tuple[float, float],
    settings: SweepSettings,
    confirm: Callable[[str], Awaitable[bool]],
    say: Callable[[str], None],
) -> list[tuple[Station, ...]]:
    """Measure every drive at its stations with the drives on.

    Args:
        conn: an open connection, drives off.
        plan: the safe start and the stations.
        calibration: the calibration in use so far, to know where the drives are before enabling.
        drive_limits: (low, high) rad.
        settings: speed and settling.
        confirm: asked with a description of what will move; nothing moves unless it returns True.
        say: progress lines for the user.

    Returns:
        Per drive, its stations.

    Raises:
        Aborted: not confirmed. StartRefused: the start cannot be estimated. SweepError: a drive did not settle.
        LinkFailed, PortBusy: as `McuConnection.next_state`.
    """
    readings = await conn.fresh_states(max(20, conn.rate_hz // 10))
    mean = np.mean([e.state.adc for e in readings], axis=0)
    start = estimate_angles(mean.tolist(), calibration, drive_limits)
    sweep = Sweep(plan, start, settings)
    lows = [math.degrees(s[0]) for s in plan.stations]
    highs = [math.degrees(s[-1]) for s in plan.stations]
    question = (
        f"The drives will be ENABLED. Each of the 6 drives in turn moves through {len(plan.stations[0])} stations "
        f"between {min(lows):.0f}° and {max(highs):.0f}° (the others hold the home pose) at "
        f"{math.degrees(settings.speed):g}°/s, then returns home; at the end the drives go limp. "
        "Keep hands and objects clear of the robot."
    )
    if not await confirm(question):
        raise Aborted("not confirmed: nothing was enabled")
    conn.enable()
    while not (await conn.next_state()).state.enabled:
        pass  # STATEs sampled before the MCU read ENABLE; it must not be sent SETPOINTs before it is on
    leg = None
    while not sweep.done:
        event = await conn.next_state()
        if not event.state.enabled:
            raise LinkFailed(f"{conn.url}: the drives went off during the calibration")
        angles = sweep.tick(event.state.adc, event.step_us / 1e6)
        conn.send(Setpoint((angles[0], angles[1], angles[2], angles[3], angles[4], angles[5])))
        if sweep.leg is not leg and sweep.leg is not None:
            leg = sweep.leg
            what = "station" if leg.measure else "home"
            say(f"  drive {leg.drive}: {what} {round(math.degrees(leg.target), 2) + 0.0:7.2f}°")
    conn.disable()
    return [sweep.stations(d) for d in range(len(plan.start))]
