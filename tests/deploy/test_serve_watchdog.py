"""`hexapod serve`'s watchdog pings follow the control loop: a stalled loop stops them (and SIGABRT's traceback names
the stuck handler), a silent MCU is a fault and they go on.

Each test starts the real daemon in a child process with `$NOTIFY_SOCKET` naming an AF_UNIX datagram socket the
test listens on (what systemd does for `Type=notify`) and `$WATCHDOG_USEC` set, as `WatchdogSec=` does
(tests/deploy/systemd.py, its `serve` and `sim` fixtures through conftest.py). The daemon's link goes over real TCP
to the simulated STM32 (`TcpSimulator`, in this process, so its device state can be read); HTTP is a real uvicorn
socket and Zenoh a real session, both on free 127.0.0.1 ports.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable
from pathlib import Path

from prometheus_client.parser import text_string_to_metric_families

from service.sim import TcpSimulator
from tests.deploy.systemd import WATCHDOG_S, Served, pings, unit_environment


def test_a_stalled_control_loop_stops_the_pings(serve: Callable[..., Served], sim: TcpSimulator,
                                                 tmp_path: Path) -> None:
    """The watchdog must see the control loop itself, not a timer that pings regardless.

    The stall: `patched_serve.py` makes the control core's tick block while a flag file exists, so the
    control loop is stuck inside a tick as it would be on a blocking call or a deadlock. A pinger in its own
    thread would keep pinging through that; the daemon's must fall silent, and resume once the tick returns.
    Then, stalled again, it gets what systemd sends on a missed deadline (WatchdogSignal=SIGABRT, with the unit's
    Environment=): the traceback in the log must name the stuck handler.

    Why not silence the MCU instead (the simulator's `faults.silent`, or SIGSTOP on a `hexapod sim` process)?
    That is a different case: the loop is fine and handles the silence as designed (stale MCU → fault, then
    reconnect), and `Controller.is_healthy` counts fault and disconnected as healthy because restarting the
    daemon would not bring the MCU back. `test_a_silent_mcu_is_a_fault_and_the_pings_go_on` checks that side.
    """
    flag = tmp_path / "stall"
    env = {"HEXAPOD_TEST_STALL_FILE": str(flag), **unit_environment()}
    # A latched fault counts as healthy (see above), so a stale-MCU fault from a host hiccup before the stall would
    # keep the pings going and hide what this test looks for: give the daemon a stale limit no hiccup reaches.
    config = tmp_path / "hexapod.toml"
    config.write_text("[loop]\nstale_min_ms = 2500.0\n")
    d = serve("--config", str(config), link=sim.url, patched=True, env=env, zenoh=False)
    d.ready()
    ping = d.notify.wait_for("WATCHDOG", "1", timeout=5.0)
    assert ping.get("STATUS") == "mode disabled", f"the daemon must be ticking before the stall, not {ping}"

    flag.touch()
    time.sleep(0.5)  # pings sent before the loop reached the stalled tick
    t_stalled = time.monotonic()
    time.sleep(3 * WATCHDOG_S)
    assert d.proc.poll() is None
    assert pings(d.notify.since(t_stalled)) == 0, "pings went on while the control loop was stalled"

    flag.unlink()
    d.notify.wait_for("WATCHDOG", "1", timeout=3 * WATCHDOG_S)

    # What systemd then does (WatchdogSignal=SIGABRT, with the unit's Environment=): the journal shows where.
    flag.touch()
    time.sleep(0.5)
    d.signal(signal.SIGABRT)
    assert d.wait(timeout=10.0) == -signal.SIGABRT
    assert "in stalling_tick" in d.stderr()


def test_a_silent_mcu_is_a_fault_and_the_pings_go_on(serve: Callable[..., Served], sim: TcpSimulator) -> None:
    d = serve(link=sim.url, zenoh=False)
    d.ready()
    t0 = time.monotonic()
    sim.faults.silent = True
    d.notify.wait_for("STATUS", "mode fault", timeout=5.0, after=t0)
    time.sleep(2.0)
    assert pings(d.notify.since(t0)) >= 4
    metrics = {s.name: s for f in text_string_to_metric_families(d.http.get("/metrics").text) for s in f.samples}
    assert metrics["hexapod_faults_total"].labels == {"code": "stale_mcu"}
    assert metrics["hexapod_faults_total"].value == 1
