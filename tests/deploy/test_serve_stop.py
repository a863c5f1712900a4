"""Stopping `hexapod serve`: SIGTERM or SIGINT with the drives on sends DISABLE before it exits (seen on the wire by
`WireTap`), SIGTERM to the whole control group turns the drives off first and leaves no process, and a second
SIGINT forces the exit.

Each test starts the real daemon in a child process with `$NOTIFY_SOCKET` naming an AF_UNIX datagram socket the
test listens on (what systemd does for `Type=notify`) and `$WATCHDOG_USEC` set, as `WatchdogSec=` does
(tests/deploy/systemd.py, its `serve` and `sim` fixtures through conftest.py). The daemon's link goes over real TCP
to the simulated STM32 (`TcpSimulator`, in this process, so its device state can be read); HTTP is a real uvicorn
socket and Zenoh a real session, both on free 127.0.0.1 ports.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from service.sim import TcpSimulator
from tests.deploy.systemd import Served, child_pids, eventually, unit_seconds
from tests.deploy.wiretap import WireTap


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
def test_stop_signal_with_drives_enabled_sends_disable_before_exit(
    serve: Callable[..., Served], sim: TcpSimulator, sig: signal.Signals
) -> None:
    tap = WireTap(sim.address)
    try:
        d = serve(link=tap.url)
        d.ready()
        assert d.post("/v1/enable")["mode"] == "enabled"
        eventually(lambda: sim.mcu.enabled, 5.0, "the simulated MCU to report its drives on")
        eventually(lambda: "Setpoint" in tap.types(after=time.monotonic() - 0.1), 5.0, "SETPOINTs on the wire")
        trips = sim.stats().mcu.watchdog_trips

        t_sig = d.signal(sig)
        rc = d.wait(timeout=unit_seconds("TimeoutStopSec"))
        time.sleep(0.2)
        eventually(lambda: tap.closed.get(1), 2.0, "the daemon to close the link")
    finally:
        tap.stop()

    assert rc == 0, d.stderr()
    after = tap.types(after=t_sig)
    assert "Disable" in after, f"host frames after {sig.name}: {after}"
    # Nothing that could power the drives again may follow the DISABLE.
    tail = after[after.index("Disable"):]
    assert "Enable" not in tail and "Setpoint" not in tail
    assert all(n == 1 for _, n, _ in tap.frames), "the link was reconnected during the test"
    # The drives went off because the host said so, not because the MCU's watchdog gave up on it.
    assert not sim.mcu.enabled
    assert sim.stats().mcu.watchdog_trips == trips
    assert any(f.get("STOPPING") == "1" for _, f in d.notify.messages)
    assert f"{sig.name}: stopping" in d.stderr()


def test_sigterm_to_the_whole_control_group_turns_the_drives_off_first_and_leaves_no_process(
    serve: Callable[..., Served], sim: TcpSimulator
) -> None:
    """`systemctl kill`, or a unit without KillMode=mixed, sends SIGTERM to every process at once, the API's too."""
    d = serve(link=sim.url, zenoh=False)
    d.ready()
    assert d.post("/v1/enable")["mode"] == "enabled"
    eventually(lambda: sim.mcu.enabled, 5.0, "the simulated MCU to report its drives on")
    children = child_pids(d.proc.pid)
    assert children, "the REST API should run in a process of its own"
    for pid in children:
        os.kill(pid, signal.SIGTERM)
    d.signal(signal.SIGTERM)
    assert d.wait(timeout=unit_seconds("TimeoutStopSec")) == 0, d.stderr()
    log = d.stderr()
    # The API process waited for the daemon: it went down after the drives were off, not at the SIGTERM.
    assert log.index("disabled by request") < log.index("Shutting down"), log
    assert not sim.mcu.enabled
    for pid in children:
        eventually(lambda pid=pid: not Path(f"/proc/{pid}").exists() or None, 5.0, f"process {pid} to exit")


def test_a_second_sigint_forces_exit(serve: Callable[..., Served], sim: TcpSimulator) -> None:
    """With the clean stop wedged (Controller.close never returns), SIGINT waits and a second one exits."""
    d = serve(link=sim.url, patched=True, env={"HEXAPOD_TEST_WEDGE_CLOSE": "1"}, zenoh=False)
    d.ready()
    t_sig = d.signal(signal.SIGINT)
    d.notify.wait_for("STOPPING", "1", timeout=5.0, after=t_sig)
    time.sleep(1.0)
    assert d.proc.poll() is None, "the first SIGINT should wait for the clean stop"
    d.signal(signal.SIGINT)
    assert d.wait(timeout=5.0) == 130
    assert "second SIGINT" in d.stderr()
