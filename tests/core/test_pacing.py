"""Reading the link in batches while nothing moves (`service.core.pacing`): the rule, and the core keeping to it in
memory (tests/core/harness.py) — every STATE still checked, the newest answered, reading at once for a command."""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Iterator

import pytest
from hypothesis import given
from hypothesis import strategies as st

from kinematics import Pose
from protocol import Setpoint
from service.core.pacing import batch_ticks, reads_in_batches
from service.core.settings import ControllerSettings
from service.model import Mode
from tests.core.harness import SETTINGS, CoreHarness

BATCH = 4
# 100 Hz: a batch of 4 needs a state period of at least 4 ticks, a watchdog of 4 × 4 and a stale bound of 2 × 4.
BATCHED = dataclasses.replace(SETTINGS, state_rate_hz=SETTINGS.rate_hz / BATCH, watchdog_ms=200, stale_min=0.1,
                              idle_read=BATCH / SETTINGS.rate_hz)


@given(idle_read=st.floats(-1.0, 10.0, allow_nan=False), rate=st.integers(1, 1000),
       state_every=st.integers(1, 10_000), watchdog_ms=st.integers(10, 10_000), stale=st.floats(1e-3, 10.0))
def test_a_batch_never_outlasts_what_it_asks_the_state_period_a_quarter_of_the_watchdog_or_half_the_stale_bound(
        idle_read: float, rate: int, state_every: int, watchdog_ms: int, stale: float) -> None:
    period = 1.0 / rate
    ticks = batch_ticks(idle_read, period, state_every, watchdog_ms / 1000.0, stale)
    assert ticks >= 1
    if ticks > 1:
        assert ticks <= state_every, "the measured state stays as fresh as state_rate_hz says"
        assert ticks * period <= watchdog_ms / 4000.0 * (1 + 1e-9), "the SETPOINT that feeds the watchdog"
        assert ticks * period <= stale / 2 * (1 + 1e-9), "the stale-MCU timer finds a STATE, not bytes waiting"
        assert ticks * period <= idle_read * (1 + 1e-9)
    if idle_read <= 0 or state_every == 1:
        assert ticks == 1, "off: every STATE as it comes"


def test_the_shipped_settings_read_every_5_ticks_while_still_and_every_tick_with_the_state_every_tick() -> None:
    assert ControllerSettings().batch_ticks == 5  # 500 Hz, a 10 ms batch, the state at 100 Hz
    assert ControllerSettings(state_rate_hz=0).batch_ticks == 1  # a haptic use: every STATE as it comes
    assert ControllerSettings(idle_read=0).batch_ticks == 1
    assert ControllerSettings(watchdog_ms=20).batch_ticks == 2  # a quarter of 20 ms is 2.5 periods
    assert ControllerSettings(stale_min=0.006).batch_ticks == 1  # half of 6 ms is 1.5 periods


def test_only_still_modes_with_nothing_moving_or_awaited_read_in_batches() -> None:
    for mode, moving, awaiting in itertools.product(Mode, (False, True), (False, True)):
        batched = reads_in_batches(mode, moving=moving, awaiting=awaiting)
        assert batched == (mode in (Mode.ENABLED, Mode.DISABLED, Mode.FAULT) and not moving and not awaiting), \
            (mode, moving, awaiting)


@pytest.fixture
def held() -> Iterator[CoreHarness]:
    """Connected and enabled, holding, with batches of 4."""
    h = CoreHarness(BATCHED)
    try:
        h.connect()
        assert h.core.pacer.batch_ticks == BATCH
        assert h.finish(h.start("enable")) is None
        h.pump(2 * BATCH)
        yield h
    finally:
        h.close()


def _setpoint_ticks(h: CoreHarness, since: int) -> list[int]:
    return [w.tick for w in h.sent(Setpoint, since)]


def test_holding_answers_one_state_per_batch_and_checks_every_one(held: CoreHarness) -> None:
    h = held
    checked: list[float] = []
    check = h.core.safety.check

    def recording(t: float, **kw: object) -> object:
        checked.append(t)
        return check(t, **kw)  # type: ignore[arg-type]

    h.core.safety.check = recording  # type: ignore[method-assign]
    start, sequence = h.tick, h.core.sequence
    h.pump(10 * BATCH)
    ticks = _setpoint_ticks(h, start + 1)
    assert 9 <= len(ticks) <= 11, f"one SETPOINT per batch, not per STATE: {ticks}"
    assert max(b - a for a, b in itertools.pairwise(ticks)) <= BATCH, "the watchdog is fed every batch"
    assert h.core.sequence - sequence == 10 * BATCH, "every STATE is taken"
    assert len(checked) == 10 * BATCH and all(b > a for a, b in itertools.pairwise(checked)), \
        "and every one goes through the safety check, in order"
    assert h.core.modes.mode is Mode.ENABLED and h.mcu.counters.watchdog_trips == 0


def test_a_fault_in_a_state_read_in_a_batch_is_latched_within_a_batch_of_the_mcu_reporting_it(
        held: CoreHarness) -> None:
    h = held
    h.wire.block = lambda message: isinstance(message, Setpoint)  # starved: the MCU's watchdog trips
    h.pump_until(lambda: not h.mcu.enabled, 40, "the MCU's watchdog")
    tripped = h.tick
    h.wire.block = None
    h.pump_until(lambda: h.core.modes.mode is Mode.FAULT, BATCH + 1, "the fault, a batch at most later")
    assert h.tick - tripped <= BATCH + 1
    assert h.faults() == ["mcu_watchdog"]


def test_a_goal_reads_and_answers_every_state_again_at_once(held: CoreHarness) -> None:
    h = held
    h.pump(1)  # mid-batch: reading is paused now
    link = h.link
    assert link is not None and link.paused_until is not None  # type: ignore[attr-defined]
    x, y, z = h.core.geometry.home.position
    before = h.tick
    accepted = h.submit(h.plan(Pose.from_xyzrpy(x + 0.004, y, z, 0.0, 0.0, 0.0)))
    assert accepted is not None
    assert link.paused_until is None, "the goal resumed reading"  # type: ignore[attr-defined]
    assert h.sent(Setpoint, before), "the goal's first SETPOINT went out at once"
    h.pump_until(lambda: h.core.modes.mode is Mode.MOVING, 2)
    start = h.tick
    h.pump_until(lambda: h.core.modes.mode is Mode.ENABLED, 400, "the goal's end")
    moving_ticks = range(start + 1, h.tick)
    assert moving_ticks and set(moving_ticks) <= set(_setpoint_ticks(h, start + 1)), \
        "while moving, every STATE is answered in its own tick"
    end = h.tick
    h.pump(6 * BATCH)
    assert len(_setpoint_ticks(h, end + BATCH)) <= 6, "holding again: batches again"


def test_enable_from_a_batch_is_confirmed_as_quickly_as_without_batches() -> None:
    took = []
    for settings in (SETTINGS, BATCHED):
        h = CoreHarness(settings)
        try:
            h.connect()
            h.pump(3 * BATCH + 1)  # disabled and still: in batches with BATCHED
            run = h.start("enable")
            start = h.tick
            assert h.finish(run) is None
            took.append(h.tick - start)
        finally:
            h.close()
    assert took[1] <= took[0] + 1, took


def test_with_the_state_every_tick_every_state_is_answered() -> None:
    h = CoreHarness(dataclasses.replace(BATCHED, state_rate_hz=0))
    try:
        h.connect()
        assert h.core.pacer.batch_ticks == 1
        assert h.finish(h.start("enable")) is None
        start = h.tick
        h.pump(20)
        assert _setpoint_ticks(h, start + 1) == list(range(start + 1, start + 21))
    finally:
        h.close()
