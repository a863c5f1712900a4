"""The wire's faults, end to end: a goal over REST while a `FaultProxy` damages the link between real processes.

`hexapod sim --listen` and `hexapod serve --link socket://…` run as child processes; the proxy runs in this process
between them, so each case switches its fault on while the platform moves. Whatever the wire does, the daemon must
either bring the goal to where it was sent (the measured pose, from forward kinematics of the simulated pots,
settles on it) or report a fault with its cause. It must never call the goal done while the platform is elsewhere:
that is the failure a replayed STATE caused before the core's rebuild (its old stamp unwrapped as 71.6 minutes of
MCU time, and the path's clock ran to its end at 20 % of the way), and a duplicated chunk of two STATEs as well.

Zenoh is off: the REST API is the whole interface here. The daemons start as `tests/deploy/test_serve.py` starts
them, with the loaded-machine margins of `tests/e2e/test_daemons.py`.
"""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from service.sim.proxy import FaultProxy, ProxyStats
from tests.deploy.test_serve import Served, eventually, hexapod_command
from tests.deploy.test_serve import serve as serve  # the fixture, under its own name for pytest
from tests.e2e.test_daemons import LOADED_MACHINE_CONFIG, RATE_HZ
from tests.processes import end, printed_address

GOAL_S = 10.0
GOAL_DX_MM = 20.0
SIM_START_S = 60.0  # a 2-core box importing numpy and the protocol while other suites run
# How far the measured pose may be from the goal when the daemon calls it done: the path ends at rest, so the
# servos' lag there is a small fraction of this. At 20 % of the way it would be 16 mm off.
DONE_MM, DONE_DEG = 1.0, 0.2
# Where it must settle once the wire is clean again.
SETTLED_MM, SETTLED_DEG = 0.5, 0.1
SETTLE_S = 8.0


@dataclass(frozen=True)
class Case:
    """One fault: `apply` is called at the fraction `at` of the path's time; `did` says the proxy really did it."""

    apply: Callable[[FaultProxy], object]  # what it returns is not used
    did: Callable[[ProxyStats], bool]
    at: float = 0.0


def _replay(proxy: FaultProxy) -> None:
    replayed = proxy.replay_old("down", age_s=1.0)
    assert replayed is not None, "the proxy had no STATE to replay"


def _stalls(proxy: FaultProxy) -> None:
    proxy.set_faults("down", stall_s=0.1, stall_every_s=1.0)
    proxy.set_faults("up", stall_s=0.1, stall_every_s=1.3)


CASES = {
    # The control: what the other cases are compared with.
    "clean": Case(lambda proxy: None, lambda st: st.down.chunks > 0 and st.up.chunks > 0),
    "duplicated_down_chunks_10pct": Case(lambda proxy: proxy.set_faults("down", dup=0.10),
                                         lambda st: st.down.duplicated > 0),
    "old_state_replayed_at_20pct": Case(_replay, lambda st: st.down.replays == 1, at=0.2),
    "bit_flips_1e-3_both_ways": Case(lambda proxy: [proxy.set_faults(d, flip=1e-3) for d in ("down", "up")],
                                     lambda st: st.down.bits_flipped > 0 and st.up.bits_flipped > 0),
    "dropped_chunks_1pct_both_ways": Case(lambda proxy: [proxy.set_faults(d, drop=0.01) for d in ("down", "up")],
                                          lambda st: st.down.dropped > 0 and st.up.dropped > 0),
    "stalls_100ms_both_ways": Case(_stalls, lambda st: st.down.stalls >= 3 and st.up.stalls >= 3),
}


@pytest.fixture
def sim_address(tmp_path: Path) -> Iterator[tuple[str, int]]:
    """`hexapod sim --listen 127.0.0.1:0` in a child process; its (host, port), read from the line it prints."""
    log = tmp_path / "sim.log"
    with log.open("wb") as err, subprocess.Popen(
        [*hexapod_command(), "sim", "--listen", "127.0.0.1:0", "--seed", "3"],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=err, cwd=tmp_path,
    ) as proc:
        try:
            yield printed_address(proc, "hexapod sim", SIM_START_S, log.read_text)
        finally:
            end(proc, timeout=20)


def enable(d: Served) -> None:
    """Drives on, before the case's fault is applied.

    A fault latched before then (a loaded machine stalling a process past the stale limit: seen once here, with
    the proxy still clean) is not what the case tests: it is cleared and the enable retried, a bounded few times.
    """
    refusals = []
    for _ in range(3):
        if d.state()["mode"] == "fault":
            d.post("/v1/reset")
        r = d.http.post("/v1/enable")
        if r.status_code == 200:
            return
        refusals.append(f"{r.status_code} {r.text}")
    pytest.fail(f"the drives would not enable: {refusals}\nlog tail:\n{d.stderr()[-3000:]}")


def xyzrpy(pose: dict[str, float]) -> np.ndarray:
    return np.array([pose[k] for k in ("x", "y", "z", "roll", "pitch", "yaw")])


def off_by(pose: dict[str, float], goal: np.ndarray) -> tuple[float, float]:
    """(mm, deg): the largest position and orientation component of pose − goal."""
    error = np.abs(xyzrpy(pose) - goal)
    return float(error[:3].max()), float(error[3:].max())


@pytest.mark.parametrize("name", list(CASES))
def test_a_goal_through_a_damaged_wire_arrives_or_faults_never_arrives_elsewhere(
    name: str, serve: Callable[..., Served], sim_address: tuple[str, int], tmp_path: Path
) -> None:
    case = CASES[name]
    config = tmp_path / "hexapod.toml"
    config.write_text(LOADED_MACHINE_CONFIG)
    with FaultProxy(sim_address, seed=17) as proxy:
        d = serve("--config", str(config), "--rate", str(RATE_HZ), link=proxy.url, zenoh=False)
        d.ready()
        eventually(lambda: d.state()["measured"] is not None, 30.0, "a measured pose")
        enable(d)
        home = d.http.get("/v1/geometry").json()["home"]
        goal = xyzrpy(home) + np.array([GOAL_DX_MM, 0, 0, 0, 0, 0])
        before = d.state()
        accepted = d.post("/v1/goal", {"pose": dict(zip(("x", "y", "z", "roll", "pitch", "yaw"),
                                                        goal.tolist(), strict=True)), "duration": GOAL_S})
        t_goal = time.monotonic()
        applied = False
        seen: list[tuple[float, str, Any]] = []  # (s since the goal, mode, goal progress) for the report
        outcome = ""
        final: dict[str, Any] = {}
        deadline = t_goal + accepted["duration"] + 8.0
        while time.monotonic() < deadline:
            if not applied and time.monotonic() - t_goal >= case.at * accepted["duration"]:
                case.apply(proxy)
                applied = True
            state = d.state()
            goal_now = state["goal"]
            seen.append((round(time.monotonic() - t_goal, 2), state["mode"],
                         None if goal_now is None else round(goal_now["progress"], 3)))
            if state["mode"] == "fault":
                outcome, final = "fault", state
                break
            if state["mode"] == "enabled" and goal_now is None and applied:
                outcome, final = "done", state
                break
            if state["mode"] not in ("moving", "enabled"):
                outcome, final = state["mode"], state
                break
            time.sleep(0.05)
        proxy.clear_faults()
        stats = proxy.stats()
        last = final or state
        evidence = (f"case {name}: outcome {outcome or 'timeout'} at {time.monotonic() - t_goal:.2f} s; proxy {stats};"
                    f"\nlast state: {last}\nmodes seen: {seen[-12:]}\nlog tail:\n{d.stderr()[-3000:]}")
        print(f"\n{name}: {outcome or 'timeout'} at {time.monotonic() - t_goal:.2f} s; link {last['link']}; "
              f"fault {last['fault']}; proxy {stats}")
        assert applied and outcome, f"the goal neither ended nor faulted within {deadline - t_goal:.0f} s\n{evidence}"
        assert case.did(stats), f"the proxy did not do what the case is about\n{evidence}"

        missed = final["loop"]["missed"] - before["loop"]["missed"]
        elapsed = time.monotonic() - t_goal
        assert missed <= RATE_HZ * (elapsed + 1.0), f"{missed} ticks missed in {elapsed:.1f} s\n{evidence}"

        if outcome == "fault":
            fault = final["fault"]
            assert fault and fault["code"] and fault["message"], f"a fault without its cause\n{evidence}"
            return
        assert outcome == "done", f"the goal ended in mode {outcome!r}, neither arrived nor a fault\n{evidence}"
        mm, deg = off_by(final["measured"]["pose"], goal)
        assert mm <= DONE_MM and deg <= DONE_DEG, (
            f"called done {mm:.2f} mm / {deg:.3f} deg from the goal, at {elapsed:.2f} s of a "
            f"{accepted['duration']:.1f} s path\n{evidence}")

        # And it is really there: the measured pose, with the wire clean again, settles on the goal.
        settle_deadline = time.monotonic() + SETTLE_S
        while True:
            mm, deg = off_by(d.http.get("/v1/pose").json()["pose"], goal)
            if (mm <= SETTLED_MM and deg <= SETTLED_DEG) or time.monotonic() > settle_deadline:
                break
            time.sleep(0.1)
        assert mm <= SETTLED_MM and deg <= SETTLED_DEG, f"settled {mm:.3f} mm / {deg:.4f} deg off\n{evidence}"
        assert d.state()["mode"] == "enabled"
