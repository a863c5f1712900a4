"""Whole daemons, as users run them: `hexapod serve` processes on the built-in simulator, driven over their REST API
and watched over Zenoh by a subscriber of our own (loopback, multicast scouting off, explicit endpoints).

The motion checks use only what a subscriber receives: the commanded poses of the state samples, differentiated on
the MCU clock they are sampled on (`mcu_time_us`), and compared with the configured limits.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import queue
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from scipy.spatial.transform import Rotation

from service.bus import open_session, zenoh_config
from service.core.settings import ControllerSettings
from tests.net import endpoint, free_port
from tests.served import Served as Process
from tests.served import serve as start
from tests.served import stop

# The daemon's default limits (service.trajectory.MotionLimits), in the units the samples carry.
LINEAR_SPEED_MM_S = 100.0
ANGULAR_SPEED_DEG_S = 90.0
DRIVE_SPEED_DEG_S = 300.0
# A sample's commanded pose is exact; the slack covers the 0.01° SETPOINT quantisation of drive angles only.
SPEED_SLACK = 1.02
RATE_HZ = 200  # two daemons and the test share two cores: a slower loop keeps "machine busy" from faulting
# Wide watchdog and staleness margins for the same reason: a CI box running the suite can stall a process for
# tens of milliseconds, which on a robot is a fault and here would only be noise.
LOADED_MACHINE_CONFIG = "[loop]\nwatchdog_ms = 1000\nstale_min_ms = 500\n"


@dataclass
class Served(Process):
    """A daemon serving one robot, and the Zenoh endpoint it listens on."""

    robot: str = ""
    zenoh: str = ""


def serve(tmp_path: Path, robot: str, *, connect: str | None = None, loop_config: str = "") -> Served:
    zenoh_port = free_port()
    args = ["--robot", robot, "--rate", str(RATE_HZ), "--zenoh-listen", endpoint(zenoh_port)]
    if connect is not None:
        args += ["--zenoh-connect", connect]
    daemon = start(tmp_path, args, config=LOADED_MACHINE_CONFIG + loop_config, name=robot)
    return Served(daemon.proc, daemon.url, daemon.log, robot=robot, zenoh=endpoint(zenoh_port))


@dataclass
class Subscriber:
    """Every state sample and event on `keys`, as (key, payload) in arrival order."""

    session: zenoh.Session
    samples: queue.Queue[tuple[str, dict[str, Any]]] = field(default_factory=queue.Queue)

    def follow(self, key: str) -> None:
        def put(sample: zenoh.Sample) -> None:
            self.samples.put((str(sample.key_expr), json.loads(sample.payload.to_bytes())))

        self.session.declare_subscriber(key, put)

    def take_until(self, done: Any, *, timeout: float, what: str) -> list[tuple[str, dict[str, Any]]]:
        got: list[tuple[str, dict[str, Any]]] = []
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                pytest.fail(f"timed out after {timeout} s waiting for {what} ({len(got)} samples seen)")
            try:
                item = self.samples.get(timeout=min(left, 0.5))
            except queue.Empty:
                continue
            got.append(item)
            if done(*item):
                return got


@pytest.fixture
def subscriber() -> Iterator[Any]:
    sessions: list[zenoh.Session] = []

    def connect(ep: str) -> Subscriber:
        session = open_session(zenoh_config(listen=(), connect=(ep,), multicast_scouting=False))
        sessions.append(session)
        return Subscriber(session)

    yield connect
    for session in sessions:
        session.close()  # type: ignore[no-untyped-call]


@pytest.fixture
def daemons(tmp_path: Path) -> Iterator[list[Served]]:
    running: list[Served] = []
    yield running
    for served in running:
        stop(served)


def xyzrpy(pose: dict[str, float]) -> np.ndarray:
    return np.array([pose[k] for k in ("x", "y", "z", "roll", "pitch", "yaw")])


def mean_pose(served: Served, count: int = 20) -> np.ndarray:
    """The measured pose averaged over `count` readings: the simulated potentiometers are noisy."""
    readings = []
    for _ in range(count):
        readings.append(xyzrpy(served.request("GET", "/v1/pose")[1]["pose"]))
        time.sleep(0.01)
    return np.mean(readings, axis=0)


def offset(base: dict[str, float], **delta: float) -> dict[str, float]:
    return {k: base[k] + delta.get(k, 0.0) for k in ("x", "y", "z", "roll", "pitch", "yaw")}


def test_goal_follows_the_limits_on_zenoh_and_arrives(tmp_path: Path, daemons: list[Served], subscriber: Any) -> None:
    alpha = serve(tmp_path, "alpha")
    daemons.append(alpha)
    sub: Subscriber = subscriber(alpha.zenoh)
    sub.follow("hexapod/alpha/state")
    sub.follow("hexapod/alpha/events")
    sub.take_until(lambda key, d: key.endswith("/state"), timeout=30, what="the first state sample")

    status, _ = alpha.request("POST", "/v1/enable")
    assert status == 200
    _, state = alpha.request("GET", "/v1/state")
    goal = offset(state["commanded"]["pose"], x=12.0, y=-8.0, z=6.0, roll=4.0, pitch=-3.0, yaw=7.0)
    status, accepted = alpha.request("POST", "/v1/goal", {"pose": goal})
    assert status == 202, accepted

    def finished(key: str, d: dict[str, Any]) -> bool:
        return key.endswith("/events") and d["kind"] == "goal_finished" and d["id"] == accepted["id"]

    seen = sub.take_until(finished, timeout=accepted["duration"] + 30, what="goal_finished")
    kinds = [d["kind"] for key, d in seen if key.endswith("/events")]
    assert "goal_accepted" in kinds and kinds[-1] == "goal_finished"
    assert seen[-1][1]["result"] == "arrived"

    # A mode change is published at once, as a second sample of the same tick: keep the last of each tick.
    by_tick = {d["sequence"]: d for key, d in seen if key.endswith("/state") and d["commanded"] is not None}
    moving = [by_tick[k] for k in sorted(by_tick)]
    t = np.array([d["mcu_time_us"] for d in moving], dtype=np.float64) * 1e-6
    poses = np.stack([xyzrpy(d["commanded"]["pose"]) for d in moving])
    drives = np.array([d["commanded"]["drive_angles"] for d in moving])
    dt = np.diff(t)
    bad = [(a["sequence"], a["mcu_time_us"], a["mode"], b["sequence"], b["mcu_time_us"], b["mode"])
           for a, b in itertools.pairwise(moving) if b["mcu_time_us"] <= a["mcu_time_us"]]
    assert not bad, f"ticks out of MCU-clock order (sequence, µs, mode): {bad}"
    # The state is published every n-th tick (loop.state_rate_hz, default 100 Hz): nearly every one of those.
    state_hz = RATE_HZ / ControllerSettings(rate_hz=RATE_HZ).state_every
    assert len(moving) > accepted["duration"] * state_hz * 0.8, "nearly every state sample is published"
    linear = np.linalg.norm(np.diff(poses[:, :3], axis=0), axis=1) / dt
    rotations = Rotation.from_euler("xyz", poses[:, 3:], degrees=True)  # extrinsic xyz = Rz·Ry·Rx
    angular = np.degrees((rotations[1:] * rotations[:-1].inv()).magnitude()) / dt
    drive_rate = np.max(np.abs(np.diff(drives, axis=0)), axis=1) / dt
    assert linear.max() <= LINEAR_SPEED_MM_S * SPEED_SLACK, f"{linear.max():.1f} mm/s"
    assert angular.max() <= ANGULAR_SPEED_DEG_S * SPEED_SLACK, f"{angular.max():.1f} deg/s"
    assert drive_rate.max() <= DRIVE_SPEED_DEG_S * SPEED_SLACK, f"{drive_rate.max():.1f} deg/s"
    assert linear.max() > 0.5 * LINEAR_SPEED_MM_S, "the move was fast enough to test the limit"
    # Straight line in position: every commanded point lies on the segment from start to goal.
    start, end = poses[0, :3], xyzrpy(goal)[:3]
    direction = (end - start) / np.linalg.norm(end - start)
    off_line = np.linalg.norm(np.cross(poses[:, :3] - start, direction), axis=1)
    assert off_line.max() < 0.01, f"{off_line.max():.4f} mm off the straight line"

    # The measured pose (FK of the simulated potentiometers) settles on the goal.
    deadline = time.monotonic() + 10
    while True:
        _, reading = alpha.request("GET", "/v1/pose")
        error = xyzrpy(reading["pose"]) - xyzrpy(goal)
        if (np.abs(error[:3]).max() < 0.5 and np.abs(error[3:]).max() < 0.1) or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    assert np.abs(error[:3]).max() < 0.5, f"position error {error[:3]} mm"
    assert np.abs(error[3:]).max() < 0.1, f"orientation error {error[3:]} deg"
    assert alpha.request("GET", "/v1/state")[1]["mode"] == "enabled"


def test_two_daemons_on_one_zenoh_network_stay_apart(
    tmp_path: Path, daemons: list[Served], subscriber: Any
) -> None:
    alpha = serve(tmp_path, "alpha")
    daemons.append(alpha)
    beta = serve(tmp_path, "beta", connect=alpha.zenoh)  # one network: beta's session peers with alpha's
    daemons.append(beta)
    sub: Subscriber = subscriber(alpha.zenoh)
    sub.follow("hexapod/*/state")
    sub.follow("hexapod/*/events")
    robots: set[str] = set()

    def both(key: str, d: dict[str, Any]) -> bool:
        assert key.split("/")[1] == d["robot"], "a sample's key names the robot it came from"
        robots.add(d["robot"])
        return robots == {"alpha", "beta"}

    sub.take_until(both, timeout=30, what="samples of both robots")

    # Move beta only; alpha must not hear of it and must not move.
    assert beta.request("POST", "/v1/enable")[0] == 200
    before = mean_pose(alpha)
    _, beta_state = beta.request("GET", "/v1/state")
    status, accepted = beta.request("POST", "/v1/goal", {"pose": offset(beta_state["commanded"]["pose"], z=5.0)})
    assert status == 202

    def beta_finished(key: str, d: dict[str, Any]) -> bool:
        return key == "hexapod/beta/events" and d["kind"] == "goal_finished"

    seen = sub.take_until(beta_finished, timeout=accepted["duration"] + 30, what="beta's goal to finish")
    for key, d in seen:
        assert key.split("/")[1] == d["robot"]
        if d["robot"] == "alpha":
            assert d.get("kind") not in ("goal_accepted", "goal_finished")
            if key.endswith("/state"):
                assert d["mode"] == "disabled" and d["commanded"] is None
    assert any(key == "hexapod/beta/state" and d["mode"] == "moving" for key, d in seen)
    assert alpha.request("GET", "/v1/state")[1]["mode"] == "disabled"
    moved = np.abs(mean_pose(alpha) - before)
    assert moved[:3].max() < 0.2 and moved[3:].max() < 0.05, f"alpha moved {moved} (mm, deg); beta moved 5 mm"

    # Each daemon's queryable answers for its own robot only.
    for robot in ("alpha", "beta"):
        replies = list(sub.session.get(f"hexapod/{robot}/state", timeout=10.0))
        payloads = [json.loads(r.ok.payload.to_bytes()) for r in replies if r.ok is not None]
        assert payloads and {p["robot"] for p in payloads} == {robot}



def can_use_fifo() -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except (PermissionError, OSError):
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


@pytest.mark.skipif(not can_use_fifo(), reason="this user may not use SCHED_FIFO (needs RLIMIT_RTPRIO or root)")
def test_realtime_priority_puts_only_the_control_core_under_fifo(tmp_path: Path, daemons: list[Served]) -> None:
    alpha = serve(tmp_path, "alpha", loop_config="realtime_priority = 7\n")
    daemons.append(alpha)
    tasks = Path(f"/proc/{alpha.proc.pid}/task")

    def fifo_threads() -> dict[int, int]:
        out = {}
        for task in tasks.iterdir():
            with contextlib.suppress(ProcessLookupError):  # a thread may end while we look
                if os.sched_getscheduler(int(task.name)) == os.SCHED_FIFO:
                    out[int(task.name)] = os.sched_getparam(int(task.name)).sched_priority
        return out

    before = fifo_threads()
    assert list(before.values()) == [7] and alpha.proc.pid not in before, "the core alone, the HTTP side not"
    # Planning a goal runs on a worker thread the core starts: it must not inherit the real-time policy.
    assert alpha.request("POST", "/v1/enable")[0] == 200
    _, state = alpha.request("GET", "/v1/state")
    assert alpha.request("POST", "/v1/goal", {"pose": offset(state["commanded"]["pose"], z=3.0)})[0] == 202
    assert fifo_threads() == before


def _link_and_ticks(served: Served) -> tuple[int, int, str]:
    _, state = served.request("GET", "/v1/state")
    return state["link"]["frames_tx"], state["mcu_time_us"], state["mode"]


def test_holding_reads_in_batches_and_a_goal_answers_every_state(tmp_path: Path, daemons: list[Served]) -> None:
    # The state every 5 ticks and 25 ms batches: while holding, one SETPOINT per 5 STATEs (service.core.pacing),
    # over the daemon's real link to its simulator (a pty); moving, one per STATE.
    alpha = serve(tmp_path, "alpha", loop_config="state_rate_hz = 40.0\nidle_read_ms = 25.0\n")
    daemons.append(alpha)
    assert alpha.request("POST", "/v1/enable")[0] == 200
    time.sleep(0.5)
    tx0, t0, _ = _link_and_ticks(alpha)
    time.sleep(2.0)
    tx1, t1, mode = _link_and_ticks(alpha)
    held_ticks = (t1 - t0) * 1e-6 * RATE_HZ
    assert mode == "enabled" and held_ticks > 200
    assert (tx1 - tx0) / held_ticks < 0.4, f"{tx1 - tx0} frames sent in {held_ticks:.0f} ticks of holding"
    assert (tx1 - tx0) / held_ticks > 0.1, "and the watchdog is still fed"

    _, state = alpha.request("GET", "/v1/state")
    status, accepted = alpha.request("POST", "/v1/goal", {"pose": offset(state["commanded"]["pose"], x=15.0),
                                                          "duration": 2.0})
    assert status == 202, accepted
    time.sleep(0.1)
    tx2, t2, mode = _link_and_ticks(alpha)
    time.sleep(1.5)
    tx3, t3, mode3 = _link_and_ticks(alpha)
    moving_ticks = (t3 - t2) * 1e-6 * RATE_HZ
    assert mode == mode3 == "moving", (mode, mode3)
    assert (tx3 - tx2) / moving_ticks > 0.9, f"{tx3 - tx2} frames sent in {moving_ticks:.0f} ticks of moving"
    deadline = time.monotonic() + accepted["duration"] + 10
    while alpha.request("GET", "/v1/state")[1]["mode"] == "moving" and time.monotonic() < deadline:
        time.sleep(0.1)
    _, state = alpha.request("GET", "/v1/state")
    assert state["mode"] == "enabled" and state["fault"] is None, state["fault"]
    assert abs(state["measured"]["pose"]["x"] - state["commanded"]["pose"]["x"]) < 0.5
