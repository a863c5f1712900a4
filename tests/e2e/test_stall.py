"""The drive speed limit holds whatever the host does: a real daemon (`hexapod serve`, a process of its own)
stopped with SIGSTOP for 60 ms in the middle of its goals, measured on the simulator's true drive angles.

Before the path clock (docs/architecture.md, "The path clock"), 14 goals in 16 had the drives slew at 360°/s, the
simulated servo's own hard limit, against the configured 300°/s: the first SETPOINTs after the stall jumped ahead
along the path, and the backlog of answers reached the MCU within one tick. The simulator runs in this process
(a thread of its own), so it keeps time while the daemon is stopped, as a real MCU does.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from service.sim import TcpSimulator
from tests.served import Served, serve, stop

DRIVE_SPEED_DEG_S = 300.0  # the configured limit (the default)
SERVO_LIMIT_DEG_S = 360.0  # the simulated servo's own
# Up and rolling, down and rolling back: the planner stretches these to the drive limit (~290°/s at their peak),
# so that a jump after a stall has no room under it.
GOALS = ({"x": 0.0, "y": 0.0, "z": 173.0, "roll": 6.0, "pitch": 0.0, "yaw": 0.0},
         {"x": 0.0, "y": 0.0, "z": 133.0, "roll": -6.0, "pitch": 0.0, "yaw": 0.0})
STALL_S = 0.060  # under the MCU's 100 ms watchdog
WINDOW_US = 4000  # speeds over two MCU ticks, not one: a tick's own rounding is no slew


class TrueAngles:
    """Samples the simulated drives' true angles, with the MCU's clock, every millisecond, on a thread."""

    def __init__(self, sim: TcpSimulator) -> None:
        self.sim = sim
        self.samples: list[tuple[int, np.ndarray]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="true-angles", daemon=True)

    def __enter__(self) -> TrueAngles:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(5.0)

    def _run(self) -> None:
        while not self._stop.wait(0.001):
            t_us, angles = self.sim.true_state()
            if not self.samples or t_us != self.samples[-1][0]:
                self.samples.append((t_us, angles))

    def peak_speed_deg_s(self, since: int = 0) -> float:
        """The fastest any drive turned, over windows of at least `WINDOW_US` of MCU time."""
        peak, samples, j = 0.0, self.samples[since:], 0
        for i in range(len(samples)):
            while j < i and samples[i][0] - samples[j + 1][0] >= WINDOW_US:
                j += 1
            dt = (samples[i][0] - samples[j][0]) * 1e-6
            if dt * 1e6 >= WINDOW_US:
                peak = max(peak, float(np.max(np.abs(samples[i][1] - samples[j][1]))) / dt)
        return math.degrees(peak)


@pytest.fixture
def daemon(tmp_path: Path) -> Iterator[tuple[Served, TcpSimulator]]:
    sim = TcpSimulator(seed=3).start()
    served = None
    try:
        served = serve(tmp_path, ["--link", sim.url, "--no-zenoh"])
        yield served, sim
    finally:
        if served is not None:
            stop(served)
        sim.stop()


def _goal(served: Served, pose: dict[str, float], stall: bool) -> None:
    status, body = served.request("POST", "/v1/goal", {"pose": pose})
    assert status == 202, body
    if stall:
        time.sleep(0.4 * float(body["duration"]))
        os.kill(served.proc.pid, signal.SIGSTOP)
        try:
            time.sleep(STALL_S)
        finally:
            os.kill(served.proc.pid, signal.SIGCONT)
    served.wait(lambda s: s["mode"] == "enabled", "the goal's end")


def test_a_stalled_daemon_never_drives_faster_than_the_limit(daemon: tuple[Served, TcpSimulator]) -> None:
    served, sim = daemon
    status, body = served.request("POST", "/v1/enable")
    assert status == 200, body
    with TrueAngles(sim) as true:
        for pose in GOALS:  # without stalls first: what these goals peak at when nothing goes wrong
            _goal(served, pose, stall=False)
        calm = true.peak_speed_deg_s()
        stalled_from = len(true.samples)
        for pose in GOALS * 2:
            _goal(served, pose, stall=True)
        stalled = true.peak_speed_deg_s(stalled_from)
    state = served.state()
    assert state["fault"] is None and state["mode"] == "enabled", state["fault"]
    assert calm > 200.0, f"the goals are too slow to show anything ({calm:.0f}°/s)"
    # The servo's first-order lag turns a step of the target into a decaying speed: a held-up path rejoined one
    # step a tick peaks a little above the path's own speed, never near the servo's 360°/s.
    assert stalled <= DRIVE_SPEED_DEG_S * 1.05, f"{stalled:.0f}°/s after stalls ({calm:.0f}°/s without)"
    assert stalled < SERVO_LIMIT_DEG_S * 0.95
