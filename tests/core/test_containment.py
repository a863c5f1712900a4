"""Exceptions contained in the tick, and the bug the state machine found that made one.

An exception while handling what the MCU sent, or preparing the next command, is an `internal` fault with its
cause (and the traceback in the journal); the events decoded with it are still handled. The bug: with batched
reads, a tick of wire latency and an MCU reset while enabled, the tick prepared the next SETPOINT on a session
the reset had already made IDLE; `LocalProtocolError` left `on_data`, the `McuReset` event after it was never
handled, and the reset surfaced late as `stale_mcu`.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Iterator

import pytest

from service.model import Mode
from tests.core.harness import SETTINGS, CoreHarness
from tests.core.test_core_machine import BatchedCoreMachine, run_schedule

BATCHED = dataclasses.replace(SETTINGS, state_rate_hz=SETTINGS.rate_hz / 2, idle_read=0.02)


def test_the_schedule_the_state_machine_found_latches_mcu_reset() -> None:
    """The machine's own shrunk failing run (BatchedCoreMachine, hypothesis seed 3 before the fix), step by step
    with every invariant after each."""
    machine = BatchedCoreMachine()
    run_schedule(machine, [
        lambda m: m.connect(before_wrap=None),
        lambda m: m.latency(ticks=1),
        lambda m: m.command(after=0, name="enable", now=False),
        lambda m: m.command(after=2, name="enable", now=False),
        lambda m: m.mcu_fault(after=2, drive=0, kind="reset"),
        lambda m: m.tick(ticks=25),
    ])
    assert machine.h.faults()[:1] == ["mcu_reset"]


@pytest.fixture
def batched() -> Iterator[CoreHarness]:
    h = CoreHarness(BATCHED)
    try:
        h.connect()
        yield h
    finally:
        h.close()


@pytest.mark.parametrize("latency", [0, 1, 2])
@pytest.mark.parametrize("ticks_after_enable", range(6))
def test_an_mcu_reset_while_enabled_is_an_mcu_reset_fault(batched: CoreHarness, latency: int,
                                                         ticks_after_enable: int) -> None:
    """Every schedule of the class: batched reads, frames in flight, the reset landing a few ticks after an
    ENABLE (confirmed or not yet): the reset is what is latched, at once, never an error out of the tick."""
    h = batched
    h.wire.up_delay = latency
    h.start("enable", now=False)
    h.pump(ticks_after_enable)
    h.mcu.reset()
    h.pump_until(lambda: h.core.modes.mode is not Mode.ENABLED, 10 + 2 * latency, "the reset noticed")
    assert h.faults()[:1] == ["mcu_reset"] or (h.faults() == [] and h.core.modes.mode is Mode.DISABLED), \
        (h.faults(), h.mode_reasons())
    assert "internal" not in h.faults()


def test_an_exception_in_a_tick_is_an_internal_fault_and_the_events_after_it_are_handled(
        batched: CoreHarness, caplog: pytest.LogCaptureFixture) -> None:
    h = batched
    link = h.link
    assert link is not None
    h.pump(3)
    link.pause_until(h.loop.time() + 10 * h.period)  # five STATEs wait, then come in one chunk
    h.pump(5)
    sequence = h.core.sequence
    update = h.core.measure.update
    calls = 0

    def failing_once(adc: object) -> tuple[float, ...]:
        nonlocal calls
        calls += 1
        if calls == 1:
            raise ValueError("a calibration that cannot take these counts (test)")
        return update(adc)  # type: ignore[arg-type]

    h.core.measure.update = failing_once  # type: ignore[method-assign]
    with caplog.at_level(logging.ERROR, "service.controller"):
        link.resume()
        h.settle()
    assert h.faults() == ["internal"]
    assert h.core.fault is not None and "ValueError" in h.core.fault.message and "(test)" in h.core.fault.message
    assert any(r.exc_info is not None and "internal error" in r.getMessage() for r in caplog.records)
    assert calls >= 5 and h.core.sequence - sequence == calls - 1  # the other STATEs of the chunk: all handled
