"""End to end: `hexapod serve --link socket://…` drives the C firmware's host build (`hexapod-fw --listen`).

Handshake, enable, a goal that arrives within 0.5 mm / 0.1°, and a SIGKILLed daemon whose drives the firmware
switches off within its watchdog time (the firmware logs the instant on CLOCK_MONOTONIC, Python's time.monotonic).
"""

from __future__ import annotations

import re
import signal
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from tests.deploy.test_serve import Served, eventually
from tests.deploy.test_serve import serve as serve  # the fixture, under its own name for pytest
from tests.e2e.test_daemons import LOADED_MACHINE_CONFIG, RATE_HZ
from tests.e2e.test_wire_faults import enable, off_by, xyzrpy
from tests.firmware.conftest import fw_log

ARRIVED_MM, ARRIVED_DEG = 0.5, 0.1
# The daemon's watchdog_ms (deploy defaults) plus a generous margin for a loaded 2-core machine: the firmware
# checks it at each tick, and the kernel must first deliver the kill and close the socket.
WATCHDOG_SLACK_S = 1.0


def _start(serve: Callable[..., Served], tmp_path: Path, address: tuple[str, int]) -> Served:
    config = tmp_path / "hexapod.toml"
    config.write_text(LOADED_MACHINE_CONFIG)
    host, port = address
    d = serve("--config", str(config), "--rate", str(RATE_HZ), link=f"socket://{host}:{port}", zenoh=False)
    d.ready()
    eventually(lambda: d.state()["measured"] is not None, 30.0, "a measured pose from the firmware")
    return d


def _goal(d: Served, dx_mm: float, duration: float) -> np.ndarray:
    home = d.http.get("/v1/geometry").json()["home"]
    goal = xyzrpy(home) + np.array([dx_mm, 0, 0, 0, 0, 0])
    d.post("/v1/goal", {"pose": dict(zip(("x", "y", "z", "roll", "pitch", "yaw"), goal.tolist(), strict=True)),
                        "duration": duration})
    return goal


def test_the_daemon_drives_the_host_firmware_to_a_goal(
    serve: Callable[..., Served], host_firmware: Callable[..., tuple[str, int]], tmp_path: Path
) -> None:
    d = _start(serve, tmp_path, host_firmware("--seed", "5"))
    assert d.state()["link"] is not None
    enable(d)
    goal = _goal(d, 15.0, 2.0)
    deadline = time.monotonic() + 20.0
    mm = deg = float("inf")
    while time.monotonic() < deadline:
        state = d.state()
        assert state["mode"] != "fault", f"fault: {state['fault']}\n{d.stderr()[-3000:]}\n{fw_log(tmp_path)}"
        if state["mode"] == "enabled" and state["goal"] is None:
            mm, deg = off_by(d.http.get("/v1/pose").json()["pose"], goal)
            if mm <= ARRIVED_MM and deg <= ARRIVED_DEG:
                break
        time.sleep(0.1)
    assert mm <= ARRIVED_MM and deg <= ARRIVED_DEG, f"{mm:.3f} mm / {deg:.4f} deg off\n{d.stderr()[-3000:]}"
    assert "drives on" in fw_log(tmp_path)


def test_a_killed_daemon_has_the_firmware_disable_the_drives_within_its_watchdog_time(
    serve: Callable[..., Served], host_firmware: Callable[..., tuple[str, int]], tmp_path: Path
) -> None:
    d = _start(serve, tmp_path, host_firmware("--seed", "6"))
    enable(d)
    _goal(d, 20.0, 5.0)
    eventually(lambda: d.state()["mode"] == "moving" or None, 10.0, "the platform moving")
    match = re.search(r"watchdog_ms = (\d+)", LOADED_MACHINE_CONFIG)
    assert match is not None
    watchdog_s = int(match.group(1)) / 1000.0
    killed_at = time.monotonic()
    d.signal(signal.SIGKILL)

    def drives_off() -> float | None:
        times = [float(t) for t in re.findall(r"drives off at monotonic=([\d.]+)", fw_log(tmp_path))]
        later = [t for t in times if t >= killed_at]
        return later[0] if later else None

    off_at = eventually(drives_off, 10.0, "the firmware switching the drives off")
    assert off_at - killed_at <= watchdog_s + WATCHDOG_SLACK_S, (
        f"drives off {off_at - killed_at:.3f} s after the kill (watchdog {watchdog_s} s)\n{fw_log(tmp_path)}")
