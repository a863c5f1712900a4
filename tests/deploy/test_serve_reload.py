"""SIGHUP to `hexapod serve` reloads the motion limits and the log level without dropping the link; a broken file
changes nothing.

Each test starts the real daemon in a child process with `$NOTIFY_SOCKET` naming an AF_UNIX datagram socket the
test listens on (what systemd does for `Type=notify`) and `$WATCHDOG_USEC` set, as `WatchdogSec=` does
(tests/deploy/systemd.py, its `serve` and `sim` fixtures through conftest.py). The daemon's link goes over real TCP
to the simulated STM32 (`TcpSimulator`, in this process, so its device state can be read); HTTP is a real uvicorn
socket and Zenoh a real session, both on free 127.0.0.1 ports.
"""

from __future__ import annotations

import signal
from collections.abc import Callable
from pathlib import Path

import pytest

from service.sim import TcpSimulator
from tests.deploy.systemd import Served, eventually
from tests.net import free_port


def _config(path: Path, *, sim_url: str, http_port: int, speed: float, accel: float, level: str = "info") -> None:
    path.write_text(
        f"""
robot = "hup"
[link]
url = "{sim_url}"
[http]
host = "127.0.0.1"
port = {http_port}
[zenoh]
enabled = false
[loop]
# The simulator is a thread of the test's own process, starved with it on a loaded machine: its silence is a
# real MCU's silence to the daemon, and this test is about the reload, not the stale check.
stale_min_ms = 250
[limits]
linear_speed_mm_s = {speed}
linear_accel_mm_s2 = {accel}
[log]
level = "{level}"
"""
    )


def test_sighup_reloads_limits_without_dropping_the_link(
    serve: Callable[..., Served], sim: TcpSimulator, tmp_path: Path
) -> None:
    cfg = tmp_path / "hexapod.toml"
    port = free_port()
    _config(cfg, sim_url=sim.url, http_port=port, speed=100.0, accel=500.0)
    d = serve("--config", str(cfg), http_port=port, zenoh=False)
    d.ready()
    d.post("/v1/enable")

    def move(dx_mm: float) -> float:
        accepted = d.post("/v1/goal", {"pose": {"x": dx_mm, "y": 0, "z": 0, "roll": 0, "pitch": 0, "yaw": 0},
                                       "relative": True})
        eventually(lambda: d.state()["mode"] == "enabled", 10.0, "the goal to finish")
        return float(accepted["duration"])

    before = move(10.0)
    link_before = d.state()["link"]

    # Half the speed and a quarter of the acceleration: the same distance takes exactly twice as long.
    # A changed port needs a restart; the daemon must say so and keep serving where it is.
    _config(cfg, sim_url=sim.url, http_port=free_port(), speed=50.0, accel=125.0, level="debug")
    d.signal(signal.SIGHUP)
    d.log_has("SIGHUP: reloaded limits and log level; changes to http need a restart")
    after = move(-10.0)
    # Both are rounded to 1e-6 s on output, so twice the first may be off by two of those steps.
    assert after == pytest.approx(2 * before, abs=2.01e-6)

    link_after = d.state()["link"]
    assert link_after["connected"] is True
    assert link_after["reconnects"] == link_before["reconnects"] == 0
    assert link_after["frames_rx"] > link_before["frames_rx"]
    assert sim.stats().connections == 1  # the very same TCP connection
    assert d.state()["mode"] == "enabled"  # the drives stayed on through the reload

    # A broken file changes nothing: the limits loaded last stay.
    cfg.write_text("[limits]\nlinear_speed_mm_s = -1\n")
    d.signal(signal.SIGHUP)
    d.log_has("SIGHUP: configuration not reloaded")
    assert move(10.0) == pytest.approx(after, rel=1e-6)
    assert d.proc.poll() is None
