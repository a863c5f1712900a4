"""The core's snapshots reuse what did not change (service/core/snapshots.py), and never hide what did: an error
counter or a mode change shows in the very next snapshot (the next tick's: a frame dropped has none of its own), the
frame counts within `LINK_REFRESH_S`."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest

from kinematics import Pose
from service.core.snapshots import LINK_REFRESH_S
from service.model import Mode
from tests.core.harness import CoreHarness


@pytest.fixture
def enabled() -> Iterator[CoreHarness]:
    h = CoreHarness()
    try:
        h.connect()
        assert h.finish(h.start("enable")) is None
        h.pump(3)
        yield h
    finally:
        h.close()


def test_holding_the_commanded_reading_is_the_same_object_and_still_the_commander_s(enabled: CoreHarness) -> None:
    h = enabled
    first = h.core.snapshot.commanded
    h.pump(5)
    snap = h.core.snapshot
    assert snap.commanded is first
    assert snap.commanded is not None
    assert snap.commanded.pose is h.core.commander.pose
    assert snap.commanded.drive_angles == tuple(h.core.commander.angles.tolist())


def test_a_moving_command_gives_a_new_commanded_reading_every_tick(enabled: CoreHarness) -> None:
    h = enabled
    x, y, z = h.core.geometry.home.position
    accepted = h.submit(h.plan(Pose.from_xyzrpy(x + 0.005, y, z, 0.0, 0.0, math.radians(2.0))))
    assert accepted is not None
    h.pump(2)
    readings = []
    for _ in range(4):
        h.pump()
        snap = h.core.snapshot
        assert snap.mode is Mode.MOVING and snap.commanded is not None
        assert snap.commanded.pose is h.core.commander.pose
        readings.append(snap.commanded)
    assert len({id(r) for r in readings}) == 4


def test_a_crc_error_shows_in_the_next_snapshot_and_frame_counts_within_the_refresh(enabled: CoreHarness) -> None:
    h = enabled
    before = h.core.snapshot.link
    h.wire.up_faults.append(("flip", 3))
    h.pump(2)  # the corrupted STATE is dropped: the next one's tick builds the snapshot that counts it
    after = h.core.snapshot.link
    assert after.crc_errors + after.framing_errors == before.crc_errors + before.framing_errors + 1
    assert after.dropped_bytes > before.dropped_bytes
    frames = after.frames_rx
    h.pump(math.ceil(LINK_REFRESH_S * h.settings.rate_hz) + 1)
    assert h.core.snapshot.link.frames_rx > frames
    assert h.core.snapshot.link.frames_rx == h.core.outbox.session.stats.frames_rx  # type: ignore[union-attr]


def test_the_link_going_down_shows_at_once(enabled: CoreHarness) -> None:
    h = enabled
    assert h.core.snapshot.link.connected
    h.core.link_lost("test")
    snap = h.core.snapshot
    assert snap.mode is Mode.DISCONNECTED and not snap.link.connected and snap.commanded is None
