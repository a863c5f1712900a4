"""What the load mode measures besides /v1/state: the per-tick kinematics baseline, a Zenoh subscriber, /proc."""

from __future__ import annotations

import contextlib
import json
import math
import threading
import time
from typing import Any

import zenoh

from bench.lib import procfs
from service.bus import events_key, open_session, state_key, zenoh_config

HTTP_WORKER = "service.api.worker"
# One pass over the path is ~4 ms; a turn repeats passes for at least this long, the best turn counts.
TURN_S = 0.02
TURNS = 7


def kinematics_per_tick() -> float:
    """Seconds for one `kinematics.forward` + one `kinematics.inverse` call, as the control loop makes them.

    On a smooth 500 Hz path about home (bench/kinematics.py's), FK seeded with the previous tick's pose and
    warm-started IK with the previous tick's joints; best of TURNS turns, so a busy moment of the machine does
    not count. This is the yardstick the daemon's CPU time per tick is divided by.

    Returns:
        Seconds per pair of calls.
    """
    import numpy as np

    from kinematics import Geometry, Pose, forward, inverse

    geometry = Geometry.default()
    times = np.arange(0.0, 1.0, 1.0 / 500)
    amplitude = np.array([0.012, 0.010, 0.008, *np.radians([4.0, 3.0, 5.0])])
    frequency = np.array([0.5, 0.7, 0.9, 1.1, 0.6, 0.8])
    path = geometry.home.xyzrpy() + amplitude * np.sin(2.0 * math.pi * np.outer(times, frequency))
    poses = [Pose.from_xyzrpy(*row) for row in path]
    joints = [inverse(geometry, pose).joints for pose in poses]
    thetas = [j[:, 0].copy() for j in joints]
    ticks = list(zip(poses, [joints[0], *joints[:-1]], thetas, [poses[0], *poses[:-1]], strict=True))

    def one_pass() -> None:
        for pose, joint_seed, theta, pose_seed in ticks:
            forward(geometry, theta, pose_seed)
            inverse(geometry, pose, joint_seed)

    start = time.perf_counter()
    one_pass()  # warm: the first pass pays for the caches
    passes = max(1, math.ceil(TURN_S / max(time.perf_counter() - start, 1e-9)))
    best = math.inf
    for _ in range(TURNS):
        start = time.perf_counter()
        for _ in range(passes):
            one_pass()
        best = min(best, (time.perf_counter() - start) / (passes * len(ticks)))
    return best


class ZenohWatch:
    """A real Zenoh session in the bench process, subscribed to a robot's state samples and events.

    Multicast scouting off, listening nowhere, connected to the daemon's endpoint only: as `hexapod watch` is.
    Counts state samples and keeps every fault event; the callbacks run on Zenoh's threads, so under a lock.

    Args:
        endpoint: the daemon's Zenoh listen endpoint, e.g. ``tcp/127.0.0.1:7447``.
        robot: the robot name the keys are namespaced by.
    """

    def __init__(self, endpoint: str, robot: str = "default") -> None:
        self._lock = threading.Lock()
        self._samples = 0
        self._faults: list[dict[str, Any]] = []
        self.session = open_session(zenoh_config(listen=(), connect=(endpoint,), multicast_scouting=False))
        self._subscribers = [self.session.declare_subscriber(state_key(robot), self._on_state),
                             self.session.declare_subscriber(events_key(robot), self._on_event)]

    def _on_state(self, _sample: zenoh.Sample) -> None:
        # Count only: parsing 500 samples a second would take this process's GIL from the baseline's timing.
        with self._lock:
            self._samples += 1

    def _on_event(self, sample: zenoh.Sample) -> None:
        try:
            event = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        if event.get("kind") == "fault":
            with self._lock:
                self._faults.append(event)

    def counts(self) -> tuple[int, int]:
        """(state samples received, fault events received) since the session opened."""
        with self._lock:
            return self._samples, len(self._faults)

    def faults(self, since: int = 0) -> list[dict[str, Any]]:
        """The fault events from the `since`-th on."""
        with self._lock:
            return self._faults[since:]

    def wait_for_samples(self, count: int, timeout: float) -> bool:
        """Wait until `count` state samples have arrived (the subscriber matched); False after `timeout` s."""
        deadline = time.monotonic() + timeout
        while self.counts()[0] < count:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.05)
        return True

    def close(self) -> None:
        """Undeclare the subscribers and close the session."""
        for subscriber in self._subscribers:
            with contextlib.suppress(zenoh.ZError):
                subscriber.undeclare()  # type: ignore[no-untyped-call]
        self.session.close()  # type: ignore[no-untyped-call]


def process_figures(pid: int) -> dict[str, Any]:
    """CPU seconds and memory of the daemon and of its REST API child (found among its children by module).

    Args:
        pid: the daemon's pid.

    Returns:
        ``cpu_s``, ``rss_kib``, ``pss_kib`` of the daemon; ``http_pid`` and the same three of the HTTP child, as
        ``http_*`` (None when it has none right now, e.g. while it is being restarted).

    Raises:
        OSError: the daemon is gone.
    """
    out: dict[str, Any] = {"cpu_s": procfs.cpu_seconds(pid), "rss_kib": procfs.rss_kib(pid),
                           "pss_kib": procfs.pss_kib(pid)}
    child = procfs.child_running(pid, HTTP_WORKER)
    out.update(http_pid=child, http_cpu_s=None, http_rss_kib=None, http_pss_kib=None)
    if child is not None:
        try:
            out.update(http_cpu_s=procfs.cpu_seconds(child), http_rss_kib=procfs.rss_kib(child),
                       http_pss_kib=procfs.pss_kib(child))
        except OSError:
            out["http_pid"] = None  # it exited between the listing and the reading
    return out
