"""`hexapod serve` as systemd runs it: readiness, watchdog, signals and metrics, end to end.

Each test starts the real daemon in a child process with `$NOTIFY_SOCKET` naming an AF_UNIX datagram socket
the test listens on (what systemd does for `Type=notify`) and `$WATCHDOG_USEC` set, as `WatchdogSec=` does.
The daemon's link goes over real TCP to the simulated STM32 (`TcpSimulator`, in this process, so its device
state can be read), in some tests through `WireTap`, a relay that decodes every frame the host sends. HTTP is a
real uvicorn socket and Zenoh a real session, both on free 127.0.0.1 ports.
"""

from __future__ import annotations

import contextlib
import os
import re
import selectors
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import httpx
import pytest
from prometheus_client.parser import text_string_to_metric_families

from protocol import Decoder
from service.sim import TcpSimulator
from tests.net import free_port

REPO = Path(__file__).resolve().parents[2]
UNIT = REPO / "deploy" / "hexapod.service"
PATCHED_SERVE = Path(__file__).with_name("patched_serve.py")

# $WATCHDOG_USEC for every test: 1 s, so the daemon pings every 0.25 s and a stall shows within a second.
WATCHDOG_S = 1.0
START_TIMEOUT_S = 60.0  # the unit's TimeoutStartSec

T = TypeVar("T")


def unit_seconds(key: str) -> float:
    """A plain-seconds setting of the shipped unit, e.g. TimeoutStopSec, so the tests hold the daemon to it."""
    m = re.search(rf"^{key}=(\d+)\s*$", UNIT.read_text(), re.MULTILINE)
    assert m, f"{UNIT} has no {key}= in plain seconds"
    return float(m.group(1))


def unit_environment() -> dict[str, str]:
    """The variables the shipped unit's Environment= lines set."""
    pairs = re.findall(r"^Environment=(\w+)=(\S*)\s*$", UNIT.read_text(), re.MULTILINE)
    return dict(pairs)


def eventually(fn: Callable[[], T | None], timeout: float, what: str) -> T:
    deadline = time.monotonic() + timeout
    while True:
        value = fn()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.1f} s waiting for {what}")
        time.sleep(0.05)


def probe_tcp(port: int) -> str:
    """ "accepts" if 127.0.0.1:`port` takes a connection right now, else why not."""
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=1.0):
            return "accepts"
    except OSError as exc:
        return f"refused: {exc}"


def hexapod_command() -> list[str]:
    """The console script systemd's ExecStart runs, from the venv running the tests."""
    exe = Path(sys.executable).with_name("hexapod")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "service.cli"]


class NotifySocket:
    """The systemd side of sd_notify: a bound datagram socket, read at once by a thread, as PID 1 reads it.

    Reading promptly matters: Linux queues only a few datagrams per socket, and a daemon whose pings are not
    read would see its sends refused, which is not what happens under systemd.
    """

    def __init__(self) -> None:
        # AF_UNIX paths are limited to 108 bytes; pytest's tmp_path can be longer than that.
        self._dir = tempfile.mkdtemp(prefix="hx-notify-")
        self.path = os.path.join(self._dir, "notify.sock")
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._sock.bind(self.path)
        self._sock.settimeout(0.1)
        self._lock = threading.Lock()
        self._messages: list[tuple[float, dict[str, str]]] = []  # (monotonic receive time, fields)
        self._closing = threading.Event()
        # Run by the reader the moment a READY=1 arrives; what it returns is stored as the message's "_probe".
        self.on_ready: Callable[[], str] | None = None
        self._thread = threading.Thread(target=self._read, name="notify-socket", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._closing.is_set():
            try:
                data = self._sock.recv(4096)
            except TimeoutError:
                continue
            fields = dict(line.split("=", 1) for line in data.decode().splitlines() if "=" in line)
            if fields.get("READY") == "1" and self.on_ready is not None:
                fields["_probe"] = self.on_ready()
            with self._lock:
                self._messages.append((time.monotonic(), fields))

    @property
    def messages(self) -> list[tuple[float, dict[str, str]]]:
        with self._lock:
            return list(self._messages)

    def wait_for(
        self, key: str, value: str | None = None, timeout: float = 10.0, after: float | None = None
    ) -> dict[str, str]:
        """The first message with `key` (equal to `value` if given) received after `after` (default: now)."""
        start = time.monotonic() if after is None else after

        def found() -> dict[str, str] | None:
            for fields in self.since(start):
                if key in fields and (value is None or fields[key] == value):
                    return fields
            return None

        try:
            return eventually(found, timeout, f"{key}={value or '*'} on the notify socket")
        except AssertionError as exc:
            raise AssertionError(f"{exc}; last messages: {[f for _, f in self.messages[-5:]]}") from None

    def since(self, t: float) -> list[dict[str, str]]:
        return [f for when, f in self.messages if when >= t]

    def close(self) -> None:
        self._closing.set()
        self._thread.join(timeout=5)
        self._sock.close()
        with contextlib.suppress(OSError):
            os.unlink(self.path)
        with contextlib.suppress(OSError):
            os.rmdir(self._dir)


def pings(messages: list[dict[str, str]]) -> int:
    return sum(1 for m in messages if m.get("WATCHDOG") == "1")


class WireTap:
    """A TCP relay between the daemon and the simulator that decodes every frame the host sends.

    `frames` holds (monotonic time, connection number, message type name) in arrival order; `closed` the
    monotonic time each host connection ended.
    """

    def __init__(self, target: tuple[str, int]) -> None:
        self._target = target
        self._listener = socket.create_server(("127.0.0.1", 0))
        self.url = f"socket://127.0.0.1:{self._listener.getsockname()[1]}"
        self._wake_r, self._wake_w = socket.socketpair()
        self._lock = threading.Lock()
        self.frames: list[tuple[float, int, str]] = []
        self.closed: dict[int, float] = {}
        self._thread = threading.Thread(target=self._run, name="wire-tap", daemon=True)
        self._thread.start()

    def types(self, after: float = 0.0) -> list[str]:
        with self._lock:
            return [name for t, _, name in self.frames if t >= after]

    def stop(self) -> None:
        self._wake_w.send(b"x")
        self._thread.join(timeout=5)
        for s in (self._listener, self._wake_r, self._wake_w):
            s.close()

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self._listener, selectors.EVENT_READ, None)
        sel.register(self._wake_r, selectors.EVENT_READ, None)
        open_socks: list[socket.socket] = []
        connections = 0
        try:
            while True:
                for key, _ in sel.select():
                    if key.fileobj is self._wake_r:
                        return
                    if key.fileobj is self._listener:
                        host, _ = self._listener.accept()
                        mcu = socket.create_connection(self._target)
                        connections += 1
                        decoder = Decoder()
                        sel.register(host, selectors.EVENT_READ, (connections, host, mcu, decoder))
                        sel.register(mcu, selectors.EVENT_READ, (connections, mcu, host, None))
                        open_socks += [host, mcu]
                        continue
                    number, src, dst, decoder = key.data
                    if src.fileno() == -1:  # both ends were readable at once, and the other event closed this pair
                        continue
                    try:
                        data = src.recv(65536)
                    except OSError:
                        data = b""
                    if not data:
                        now = time.monotonic()
                        with self._lock:
                            self.closed.setdefault(number, now)
                        for s in (src, dst):
                            sel.unregister(s)
                            s.close()
                        continue
                    with contextlib.suppress(OSError):
                        dst.sendall(data)
                    if decoder is not None:
                        decoder.feed(data)
                        now = time.monotonic()
                        with self._lock:
                            self.frames += [(now, number, type(f.message).__name__) for f in decoder]
        finally:
            for s in open_socks:
                s.close()
            sel.close()


@dataclass
class Served:
    """One running `hexapod serve` child process."""

    proc: subprocess.Popen[bytes]
    base_url: str
    notify: NotifySocket
    stderr_path: Path
    http: httpx.Client = field(init=False)

    def __post_init__(self) -> None:
        self.http = httpx.Client(base_url=self.base_url, timeout=5.0)

    @property
    def port(self) -> int:
        return int(self.base_url.rsplit(":", 1)[1])

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def state(self) -> dict[str, Any]:
        r = self.http.get("/v1/state")
        assert r.status_code == 200, r.text
        return dict(r.json())

    def post(self, path: str, body: dict[str, Any] | None = None) -> dict[str, Any]:
        r = self.http.post(path, json=body)
        assert r.status_code in (200, 202), f"POST {path}: {r.status_code} {r.text}"
        return dict(r.json())

    def ready(self) -> dict[str, str]:
        return self.notify.wait_for("READY", "1", timeout=START_TIMEOUT_S, after=0.0)

    def signal(self, sig: signal.Signals) -> float:
        self.proc.send_signal(sig)
        return time.monotonic()

    def wait(self, timeout: float) -> int:
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"daemon still running {timeout:.1f} s later; stderr:\n{self.stderr()}") from None

    def log_has(self, text: str, timeout: float = 5.0) -> str:
        return eventually(lambda: text if text in self.stderr() else None, timeout, f"{text!r} in the log")


@pytest.fixture
def sim() -> Iterator[TcpSimulator]:
    with TcpSimulator() as s:
        yield s


@pytest.fixture
def serve(tmp_path: Path) -> Iterator[Callable[..., Served]]:
    """Start `hexapod serve` (or `patched_serve.py serve` with `patched=True`) with the given extra flags."""
    started: list[Served] = []

    def start(*args: str, link: str | None = None, patched: bool = False, env: dict[str, str] | None = None,
              http_port: int | None = None, zenoh: bool = True) -> Served:
        notify = NotifySocket()
        port = free_port() if http_port is None else http_port
        notify.on_ready = lambda: probe_tcp(port)
        cmd = [sys.executable, str(PATCHED_SERVE)] if patched else hexapod_command()
        cmd += ["serve", "--http", f"127.0.0.1:{port}"]
        if link is not None:
            cmd += ["--link", link]
        cmd += ["--zenoh-listen", f"tcp/127.0.0.1:{free_port()}"] if zenoh else ["--no-zenoh"]
        cmd += list(args)
        child_env = {k: v for k, v in os.environ.items() if k not in ("WATCHDOG_PID", "LISTEN_FDS")}
        child_env |= {"NOTIFY_SOCKET": notify.path, "WATCHDOG_USEC": str(int(WATCHDOG_S * 1e6))} | (env or {})
        stderr_path = tmp_path / f"serve-{len(started)}.log"
        with stderr_path.open("wb") as err:
            proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=err, stderr=err, env=child_env,
                                    cwd=tmp_path)
        served = Served(proc, f"http://127.0.0.1:{port}", notify, stderr_path)
        started.append(served)
        return served

    yield start
    for s in started:
        if s.proc.poll() is None:
            s.proc.kill()
            s.proc.wait(timeout=10)
        s.http.close()
        s.notify.close()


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


def _children(pid: int) -> list[int]:
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        found += [int(c) for c in (task / "children").read_text().split()]
    return found


def test_sigterm_to_the_whole_control_group_turns_the_drives_off_first_and_leaves_no_process(
    serve: Callable[..., Served], sim: TcpSimulator
) -> None:
    """`systemctl kill`, or a unit without KillMode=mixed, sends SIGTERM to every process at once, the API's too."""
    d = serve(link=sim.url, zenoh=False)
    d.ready()
    assert d.post("/v1/enable")["mode"] == "enabled"
    eventually(lambda: sim.mcu.enabled, 5.0, "the simulated MCU to report its drives on")
    children = _children(d.proc.pid)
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


def test_metrics_over_the_real_http_server(serve: Callable[..., Served], sim: TcpSimulator) -> None:
    d = serve(link=sim.url, zenoh=False)
    d.ready()
    d.post("/v1/enable")
    eventually(lambda: sim.stats().setpoints_applied > 50, 5.0, "SETPOINTs applied by the MCU")
    crc_before = d.state()["link"]["crc_errors"]
    sim.faults.corrupt_next_frame("tx")
    eventually(lambda: d.state()["link"]["crc_errors"] > crc_before, 5.0, "the corrupted frame to be counted")

    # The loop summary is refreshed twice a second; wait for one with ticks in it.
    eventually(lambda: d.state()["loop"]["rate_hz"] > 0, 5.0, "a loop summary")
    r = d.http.get("/metrics")
    state = d.state()  # after the scrape: its totals are at least the scraped ones
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/plain")
    families = {f.name: f for f in text_string_to_metric_families(r.text)}
    value = {s.name: s.value for f in families.values() for s in f.samples if s.name != "hexapod_mode"}
    modes = {s.labels["mode"]: s.value for s in families["hexapod_mode"].samples}

    assert families["hexapod_response_latency_seconds"].type == "histogram"
    assert families["hexapod_fk_iterations"].type == "histogram"
    for name in ("hexapod_loop_overruns", "hexapod_link_frames_rx", "hexapod_link_crc_errors",
                 "hexapod_link_reconnects", "hexapod_faults"):
        assert families[name].type == "counter", name
    # The loop's own figure, measured on the MCU's timestamps: what /v1/state said next (the same summary, made at
    # most every 0.5 s), not the nominal 500, which a simulator starved in this test's process on a loaded machine
    # does not keep (it skips the ticks it missed).
    assert value["hexapod_loop_rate_hz"] == pytest.approx(state["loop"]["rate_hz"], rel=0.05)
    assert 0 < value["hexapod_loop_rate_hz"] <= 500 * 1.05
    assert value["hexapod_loop_target_rate_hz"] == 500
    assert 0 < value["hexapod_response_latency_seconds_count"] <= sim.stats().setpoints_applied
    inf_bucket = [s.value for s in families["hexapod_response_latency_seconds"].samples
                  if s.name.endswith("_bucket") and s.labels["le"] == "+Inf"]
    assert inf_bucket == [value["hexapod_response_latency_seconds_count"]]
    assert value["hexapod_fk_iterations_count"] > 0
    assert 0 < value["hexapod_link_frames_rx_total"] <= state["link"]["frames_rx"]
    assert value["hexapod_link_crc_errors_total"] == state["link"]["crc_errors"] == crc_before + 1
    assert value["hexapod_loop_overruns_total"] <= state["loop"]["overruns"]
    assert value["hexapod_link_reconnects_total"] == 0
    assert modes["enabled"] == 1 and sum(modes.values()) == 1
    assert value["hexapod_link_connected"] == 1


def _cpus_allowed(task: Path) -> set[int]:
    """The CPUs a thread or process may run on, from /proc (`Cpus_allowed_list`: "0-1,3")."""
    line = next(li for li in (task / "status").read_text().splitlines() if li.startswith("Cpus_allowed_list:"))
    cpus: set[int] = set()
    for part in line.split(":", 1)[1].strip().split(","):
        first, _, last = part.partition("-")
        cpus.update(range(int(first), int(last or first) + 1))
    return cpus


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs to tell pinned from not")
def test_core_cpu_pins_the_core_and_the_main_thread_and_nothing_else(
    serve: Callable[..., Served], sim: TcpSimulator, tmp_path: Path
) -> None:
    every = set(os.sched_getaffinity(0))
    cpu = max(every)
    config = tmp_path / "pinned.toml"
    config.write_text(f"[loop]\ncore_cpu = {cpu}\n")
    d = serve("--config", str(config), link=sim.url)
    d.ready()
    tasks = Path(f"/proc/{d.proc.pid}/task")
    main = tasks / str(d.proc.pid)
    eventually(lambda: _cpus_allowed(main) == {cpu} or None, 10.0, "the main thread pinned")
    threads = {int(t.name): _cpus_allowed(t) for t in tasks.iterdir() if t.name != str(d.proc.pid)}
    # The control core alone: the worker threads it starts (to open the link, to plan) get every CPU back.
    assert sum(cpus == {cpu} for cpus in threads.values()) == 1, threads
    assert any(cpus == every for cpus in threads.values()), threads  # Zenoh's, started before the pinning
    (worker,) = _children(d.proc.pid)
    assert _cpus_allowed(Path(f"/proc/{worker}")) == every  # the REST API's process
    assert d.state()["link"]["connected"] is True

    # A CPU this process may not use (here from the benchmark's override): a warning naming it, and no pinning.
    bad = serve(link=sim.url, env={"HEXAPOD_CORE_CPU": str(max(every) + 64)})
    bad.ready()
    eventually(lambda: "the main thread is not pinned" in bad.stderr() or None, 10.0, "the warning")
    assert "the control core is not pinned" in bad.stderr()
    assert _cpus_allowed(Path(f"/proc/{bad.proc.pid}")) == every
