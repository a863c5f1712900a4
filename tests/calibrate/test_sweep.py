"""The active calibration's state machine against a model drive: slow, one drive at a time, only where planned."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.calibrate.plan import SweepPlan, plan_sweep
from service.calibrate.sweep import Sweep, SweepError, SweepSettings

GAIN = math.degrees(13.0)  # counts per radian
OFFSET = 2000.0


class Plant:
    """Six first-order drives (time constant `tau`) and their pots, noise seeded."""

    def __init__(self, angles: list[float], tau: float, noise: float, seed: int) -> None:
        self.angles = np.array(angles)
        self.tau = tau
        self.noise = noise
        self.rng = np.random.default_rng(seed)

    def read(self) -> tuple[int, ...]:
        raw = OFFSET + GAIN * self.angles + self.rng.normal(0.0, self.noise, 6)
        return tuple(int(c) for c in np.rint(raw))

    def follow(self, command: tuple[float, ...], dt: float) -> None:
        self.angles += (np.array(command) - self.angles) * (1.0 - math.exp(-dt / self.tau))


def run(sweep: Sweep, plant: Plant, dts: list[float], limit: int = 50_000) -> list[tuple[tuple[float, ...], float]]:
    """Tick until done; returns every (command, dt)."""
    out = []
    for i in range(limit):
        if sweep.done:
            return out
        dt = dts[i % len(dts)]
        command = sweep.tick(plant.read(), dt)
        out.append((command, dt))
        plant.follow(command, dt)
    raise AssertionError("the sweep did not finish")


def small_plan(points: int) -> SweepPlan:
    stations = tuple(tuple(np.linspace(math.radians(-20.0 - d), math.radians(25.0 + d), points)) for d in range(6))
    return SweepPlan(start=(0.0,) * 6, stations=stations)


@settings(max_examples=25)
@given(
    start=st.lists(st.floats(-0.2, 0.2), min_size=6, max_size=6),
    speed_deg=st.floats(20.0, 200.0),
    # STATE gaps: a steady rate, jitter, and late ones (past max_dt) that must not make a jump.
    dts=st.lists(st.floats(0.002, 0.2), min_size=1, max_size=8),
    points=st.integers(2, 4),
    seed=st.integers(0, 1000),
)
def test_the_command_starts_where_the_drives_are_ramps_one_drive_at_a_time_and_measures_every_station(
    start: list[float], speed_deg: float, dts: list[float], points: int, seed: int
) -> None:
    plan = small_plan(points)
    # settle_time 5 τ: "settled" (two windows agreeing within the tolerance) does not see an exponential tail by
    # itself, so the wait is what leaves a lag under the bound checked below (2.5 τ left ~2.6 counts of a 123°/s
    # ramp's lag: a falsified example, start 0, speed 123°/s, steady 2 ms ticks).
    s = SweepSettings(speed=math.radians(speed_deg), settle_time=0.1, settle_window=5, settle_tolerance=3.0,
                      samples=10, max_dt=0.05)
    sweep = Sweep(plan, start, s)
    ticks = run(sweep, Plant(start, tau=0.02, noise=0.5, seed=seed), dts)

    previous = tuple(start)
    low = min(min(start), *(st_[0] for st_ in plan.stations))
    high = max(max(start), *(st_[-1] for st_ in plan.stations))
    for command, dt in ticks:
        moved = [d for d in range(6) if command[d] != previous[d]]
        assert len(moved) <= 1, f"two drives moved at once: {moved}"
        step = max(abs(c - p) for c, p in zip(command, previous, strict=True))
        assert step <= s.speed * min(max(dt, 0.0), s.max_dt) + 1e-12, "a jump"
        assert all(low - 1e-12 <= c <= high + 1e-12 for c in command)
        previous = command
    assert ticks[0][0][1:] == tuple(start)[1:]  # the first command holds all but the first moving drive
    assert previous == plan.start  # every drive is back at the safe start
    for d in range(6):
        measured = sweep.stations(d)
        assert [m.angle for m in measured] == list(plan.stations[d])
        assert all(len(m.readings) == s.samples for m in measured)
        # Settled readings: their mean is the station's reading, to within the noise and the lag's tail.
        for m in measured:
            assert abs(np.mean(m.readings) - (OFFSET + GAIN * m.angle)) < 2.0


def test_a_drive_that_never_settles_stops_the_sweep_naming_it() -> None:
    plan = small_plan(2)
    s = SweepSettings(speed=math.radians(500.0), settle_time=0.0, settle_window=10, settle_tolerance=0.5,
                      settle_timeout=0.5, samples=5)
    sweep = Sweep(plan, [0.0] * 6, s)
    plant = Plant([0.0] * 6, tau=0.02, noise=200.0, seed=1)  # readings jump by hundreds of counts
    with pytest.raises(SweepError, match=r"drive 0 at 0\.00°: did not settle within 0\.5 s"):
        run(sweep, plant, [0.01])


@pytest.mark.parametrize("bad", [{"speed": 0.0}, {"samples": 0}, {"settle_window": 1.5}, {"settle_time": -1.0}])
def test_settings_refuse_nonsense(bad: dict[str, float]) -> None:
    with pytest.raises(ValueError, match=next(iter(bad))):
        SweepSettings(**bad)  # type: ignore[arg-type]


def test_the_plan_stays_inside_the_drive_limits_and_where_the_platform_can_follow() -> None:
    from kinematics import Geometry

    geometry = Geometry.default()
    plan = plan_sweep(geometry, 5, math.radians(5.0))
    low, high = geometry.drive_limits
    assert plan.start == pytest.approx((0.0,) * 6, abs=1e-9)
    for stations in plan.stations:
        assert len(stations) == 5 and list(stations) == sorted(stations)
        assert low + math.radians(5.0) - 1e-9 <= stations[0] and stations[-1] <= high - math.radians(5.0) + 1e-9
    detached = plan_sweep(geometry, 3, math.radians(5.0), rods_attached=False, span=math.radians(40.0))
    assert all(s == pytest.approx((math.radians(-20.0), 0.0, math.radians(20.0))) for s in detached.stations)
