"""`hexapod serve` as systemd runs it, end to end; here its READY=1: sent only once HTTP listens and the link state is
known, then watchdog pings; sent with the MCU unreachable too; never sent when the HTTP port is taken. The watchdog,
stopping, SIGHUP's reload, metrics and CPU pinning have the other test_serve_*.py files.

Each test starts the real daemon in a child process with `$NOTIFY_SOCKET` naming an AF_UNIX datagram socket the
test listens on (what systemd does for `Type=notify`) and `$WATCHDOG_USEC` set, as `WatchdogSec=` does
(tests/deploy/systemd.py, its `serve` and `sim` fixtures through conftest.py). The daemon's link goes over real TCP
to the simulated STM32 (`TcpSimulator`, in this process, so its device state can be read); HTTP is a real uvicorn
socket and Zenoh a real session, both on free 127.0.0.1 ports.

The harness lived here before tests/deploy/systemd.py: the names tests elsewhere import from this module (`Served`,
the `serve` fixture, `eventually`, `hexapod_command`, `probe_tcp`) are still here, for them.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

from service.sim import TcpSimulator
from tests.deploy.systemd import START_TIMEOUT_S, WATCHDOG_S, Served, pings
from tests.deploy.systemd import eventually as eventually  # re-exported: see the docstring
from tests.deploy.systemd import hexapod_command as hexapod_command
from tests.deploy.systemd import probe_tcp as probe_tcp
from tests.deploy.systemd import serve as serve  # the fixture, under its own name for pytest
from tests.net import free_port


def test_ready_only_once_http_listens_and_the_link_is_up_then_watchdog_pings(
    serve: Callable[..., Served], sim: TcpSimulator
) -> None:
    d = serve(link=sim.url)
    ready = d.ready()
    # Probed the instant READY arrived, with no retry: systemd lets dependent units start on READY.
    assert ready["_probe"] == "accepts"
    first = d.notify.messages[0][1]
    assert first.get("READY") == "1", f"something was sent before READY: {first}"
    assert ready.get("STATUS") == "mode disabled"  # the link state was known: connected, drives off
    assert d.state()["link"]["connected"] is True
    log = d.stderr()
    assert "Uvicorn running on" in log
    assert "color_message" not in log and "\x1b" not in log  # uvicorn's coloured copy stays out of the journal

    t0 = time.monotonic()
    time.sleep(3.0)
    times = [t for t, f in d.notify.messages if t >= t0 and f.get("WATCHDOG") == "1"]
    assert len(times) >= 3
    gaps = [b - a for a, b in zip([t0, *times], times, strict=False)]
    assert max(gaps) < WATCHDOG_S, f"a ping came {max(gaps):.2f} s after the previous one (watchdog {WATCHDOG_S} s)"
    assert {f.get("STATUS") for f in d.notify.since(t0) if "STATUS" in f} == {"mode disabled"}

    # STATUS= follows the mode, which is what `systemctl status` shows.
    t_enable = time.monotonic()
    d.post("/v1/enable")
    d.notify.wait_for("STATUS", "mode enabled", timeout=5.0, after=t_enable)


def test_ready_and_pings_while_the_mcu_is_unreachable(serve: Callable[..., Served]) -> None:
    """No MCU is not a reason for systemd to restart the daemon: the supervisor retries, and says so."""
    d = serve(link=f"socket://127.0.0.1:{free_port()}")  # nothing listens there
    ready = d.ready()
    assert ready["_probe"] == "accepts"
    assert ready.get("STATUS") == "mode disconnected"
    assert d.state()["link"]["connected"] is False
    t0 = time.monotonic()
    time.sleep(2.0)
    assert pings(d.notify.since(t0)) >= 2
    assert "link socket://127.0.0.1" in d.stderr()


def test_no_ready_when_the_http_port_is_taken(serve: Callable[..., Served], sim: TcpSimulator) -> None:
    with socket.create_server(("127.0.0.1", 0)) as taken:
        d = serve(link=sim.url, http_port=taken.getsockname()[1], zenoh=False)
        rc = d.wait(timeout=START_TIMEOUT_S)
        time.sleep(0.2)
    assert rc != 0
    assert rc != 2, "exit status 2 tells systemd not to restart; a busy port may free up"
    assert not any("READY" in f for _, f in d.notify.messages)
    assert "address already in use" in d.stderr().lower()
    assert rc == 1 and "cannot start: HTTP server could not listen on" in d.stderr(), "our own words, in the journal"
