"""The measured state at `state_rate_hz`: which ticks make it, and that whatever reads the measured pose between
them still gets the forward kinematics of the latest drive angles (in memory: tests/core/harness.py)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from kinematics import forward
from service.core.settings import ControllerSettings
from service.model import Mode, StateSnapshot
from tests.core.harness import SETTINGS, CoreHarness

EVERY = 4
SLOW = dataclasses.replace(SETTINGS, state_rate_hz=SETTINGS.rate_hz / EVERY)


@given(rate=st.integers(1, 1000), state_rate=st.floats(0.0, 2000.0, allow_nan=False))
def test_the_state_comes_every_nth_tick_at_most_at_its_rate(rate: int, state_rate: float) -> None:
    every = ControllerSettings(rate_hz=rate, state_rate_hz=state_rate).state_every
    assert every >= 1
    if state_rate <= 0 or state_rate >= rate:
        assert every == 1
        return
    assert every <= 1_000_000, "a rate near zero is a very long period, not an overflow"
    if every < 1_000_000:
        assert rate / every <= state_rate * (1 + 1e-9), "never more often than asked"
        assert every == 1 or rate / (every - 1) > state_rate * (1 - 1e-9), "and no less often than that allows"


def test_the_default_is_100_hz_at_500_and_every_tick_at_100() -> None:
    assert ControllerSettings(rate_hz=500).state_every == 5
    assert ControllerSettings(rate_hz=100).state_every == 1
    assert ControllerSettings(rate_hz=500, state_rate_hz=0).state_every == 1


@pytest.fixture
def slow() -> Iterator[tuple[CoreHarness, list[StateSnapshot]]]:
    h = CoreHarness(SLOW)
    published: list[StateSnapshot] = []
    h.core.listeners.add(on_state=published.append)
    try:
        h.connect()
        yield h, published
    finally:
        h.close()


def test_snapshots_and_their_listeners_come_every_nth_tick(slow: tuple[CoreHarness, list[StateSnapshot]]) -> None:
    h, published = slow
    h.pump(EVERY)  # past the connection's own snapshot
    del published[:]
    first = h.core.sequence
    h.pump(10 * EVERY)
    sequences = [s.sequence for s in published]
    assert len(sequences) == 10, sequences
    assert all(s % EVERY == 0 for s in sequences), sequences
    assert h.core.snapshot is published[-1]
    assert h.core.sequence - first == 10 * EVERY  # every tick was handled all the same


def test_a_mode_change_is_published_at_once(slow: tuple[CoreHarness, list[StateSnapshot]]) -> None:
    h, published = slow
    while h.core.sequence % EVERY != 1:  # a tick that makes no snapshot of its own
        h.pump()
    del published[:]
    h.start("enable")
    assert [s.mode for s in published] == [Mode.ENABLED]
    assert published[0].sequence % EVERY != 0
    assert published[0].measured is not None


def test_the_measured_pose_between_snapshots_is_the_fk_of_the_latest_angles(
        slow: tuple[CoreHarness, list[StateSnapshot]]) -> None:
    h, _ = slow
    while h.core.sequence % EVERY != 2:
        h.pump()
    angles = h.core.measure.angles
    assert angles is not None
    reading = h.core.measure.reading()
    assert reading is not None
    assert reading.drive_angles is angles
    expected = forward(h.core.geometry, angles, seed=h.core.geometry.home).pose
    np.testing.assert_allclose(reading.pose.xyzrpy(), expected.xyzrpy(), atol=1e-9)
    assert h.core.measure.reading() is reading  # solved once per new reading


def test_enable_between_snapshots_holds_the_latest_measurement(
        slow: tuple[CoreHarness, list[StateSnapshot]]) -> None:
    h, _ = slow
    h.pump(EVERY)
    # The platform was moved by hand since the last snapshot: drive 0 turned by 3° (the simulator has no hand on
    # the platform, so its unpowered servo is turned directly).
    h.mcu.servos._angle[0] += math.radians(3.0)
    h.pump(2)  # the MCU samples it at its next tick; the core reads that STATE the tick after
    while h.core.sequence % EVERY == 0:
        h.pump()
    stale = h.core.snapshot.measured
    assert stale is not None and h.core.measure.angles is not None
    assert h.core.measure.angles[0] - stale.drive_angles[0] > math.radians(2.0)
    assert h.finish(h.start("enable")) is None
    held = h.core.commander.angles
    assert abs(held[0] - h.core.measure.angles[0]) < math.radians(0.5), "it holds where the drive is now"
