"""Real Zenoh sessions on loopback: a free port per test, multicast scouting off, every session closed."""

from __future__ import annotations

import json
import math
import queue
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
import zenoh

from kinematics import Pose
from service.bus import open_session, zenoh_config
from service.model import (
    Event,
    EventKind,
    LinkStats,
    LoopStats,
    Mode,
    PoseReading,
    StateSnapshot,
)
from tests.net import endpoint, free_port

WAIT_S = 20.0  # generous: a loaded 2-core CI machine can take seconds to route a first declaration


@pytest.fixture
def open_sessions() -> Iterator[Callable[..., zenoh.Session]]:
    """Factory: open_sessions(listen=[...], connect=[...]) -> session; all closed at teardown."""
    sessions: list[zenoh.Session] = []

    def make(*, listen: tuple[str, ...] = (), connect: tuple[str, ...] = ()) -> zenoh.Session:
        s = open_session(zenoh_config(listen=listen, connect=connect, multicast_scouting=False))
        sessions.append(s)
        return s

    yield make
    for s in sessions:
        s.close()


@pytest.fixture
def pair(open_sessions: Callable[..., zenoh.Session]) -> tuple[zenoh.Session, zenoh.Session]:
    """(publisher session listening on a free port, subscriber session connected to it)."""
    ep = endpoint(free_port())
    pub = open_sessions(listen=(ep,))
    sub = open_sessions(connect=(ep,))
    return pub, sub


class Collector:
    """A subscriber callback that hands decoded JSON payloads to the test thread."""

    def __init__(self) -> None:
        self.q: queue.Queue[tuple[str, dict[str, Any]]] = queue.Queue()

    def __call__(self, sample: zenoh.Sample) -> None:
        self.q.put((str(sample.key_expr), json.loads(sample.payload.to_bytes())))

    def take(self, n: int, timeout: float = WAIT_S) -> list[tuple[str, dict[str, Any]]]:
        """Exactly the next n samples, failing if they do not arrive within `timeout`."""
        out = []
        deadline = time.monotonic() + timeout
        while len(out) < n:
            left = deadline - time.monotonic()
            assert left > 0, f"only {len(out)} of {n} samples arrived"
            try:
                out.append(self.q.get(timeout=left))
            except queue.Empty:
                continue
        return out

    def drain(self, settle: float = 0.5) -> list[tuple[str, dict[str, Any]]]:
        """Whatever else arrives within `settle` seconds of quiet."""
        out = []
        while True:
            try:
                out.append(self.q.get(timeout=settle))
            except queue.Empty:
                return out


def wait_until(cond: Callable[[], bool], timeout: float = WAIT_S, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


# Known SI inputs; the tests convert them independently (mm, degrees) to check the payloads.
MEASURED_XYZRPY = (0.012, -0.034, 0.151, math.radians(2.5), math.radians(-1.25), math.radians(30.0))
COMMANDED_XYZRPY = (0.010, -0.030, 0.150, math.radians(2.0), math.radians(-1.0), math.radians(29.0))
DRIVES = tuple(math.radians(a) for a in (10.0, -20.0, 30.0, -40.0, 50.0, -60.0))
TRACKING = math.radians(0.75)


def snapshot(robot: str = "alpha", sequence: int = 0, mode: Mode = Mode.MOVING) -> StateSnapshot:
    return StateSnapshot(
        robot=robot,
        stamp=1_700_000_000.0 + sequence * 0.002,
        sequence=sequence,
        mode=mode,
        link=LinkStats(connected=True, port="sim://"),
        loop=LoopStats(target_rate=500.0),
        measured=PoseReading(Pose.from_xyzrpy(*MEASURED_XYZRPY), DRIVES),
        commanded=PoseReading(Pose.from_xyzrpy(*COMMANDED_XYZRPY), DRIVES),
        tracking_error=TRACKING,
    )


def event(kind: EventKind = EventKind.MODE, **data: Any) -> Event:
    return Event(kind=kind, stamp=1_700_000_000.0, data=data)
