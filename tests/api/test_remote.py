"""The REST API in its own process (`service.api.supervisor`, `client`, `worker`): a real worker process, a real
uvicorn in it, the real controller in this process on the simulated STM32 over a pty, and httpx over loopback TCP.

What is checked is what crossing the process boundary could break: every call reaches the controller, every
refusal keeps its status and body, the token is enforced there, a dead worker comes back on the same port, the
worker ignores SIGTERM and leaves when the daemon closes the socket, a lost daemon is a 503, and the worker
loads neither numba nor numpy nor scipy. The hellos and the snapshot channel have tests of their own
(test_wire.py, test_snapshots.py).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal
import socket
import threading
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from kinematics import Geometry
from service import views
from service.api import create_app
from service.api.client import RemoteController
from service.api.contract import Refusal, Unavailable
from service.api.snapshots import SnapshotReader
from service.api.wire import (
    CHANNEL,
    PACKAGE_VERSION,
    Call,
    CallResult,
    VersionMismatch,
    WorkerConfig,
    read_message,
    send_message,
)
from service.calibration import Calibration
from service.controller import Controller
from service.daemon import HttpProcess
from service.metrics import Metrics
from service.model import FaultLatched, Mode
from service.reconnect import Backoff
from service.sim import PtySimulator
from service.trajectory import MotionLimits
from tests.api.conftest import CONNECT_TIMEOUT_S, SETTINGS, TOKEN, trap_frame, wait_for

HOME = {"x": 0.0, "y": 0.0, "z": 153.0, "roll": 0.0, "pitch": 0.0, "yaw": 0.0}
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@dataclass
class Remote:
    controller: Controller
    http: HttpProcess
    client: httpx.AsyncClient


def _config(port: int = 0, token: str | None = TOKEN) -> WorkerConfig:
    return WorkerConfig(host="127.0.0.1", port=port, token=token, robot="remote-test", geometry=Geometry.default(),
                        log_level="warning", log_format="text")


@pytest.fixture
async def remote() -> AsyncIterator[Remote]:
    # As the daemon runs it: the core on its own thread, state reads on the snapshot channel.
    sim = PtySimulator().start()
    controller = Controller(sim.port, geometry=Geometry.default(), calibration=Calibration.default(),
                            limits=MotionLimits(), settings=SETTINGS)
    http = HttpProcess(_config(), controller, Metrics(robot="remote-test").render_async,
                       backoff=Backoff(minimum=0.05, maximum=0.2), ping_interval=0.1, ping_timeout=1.5)
    try:
        await controller.start(own_thread=True)

        async def connected() -> bool:
            return controller.mode is Mode.DISABLED and controller.snapshot().measured is not None

        await wait_for(connected, timeout=CONNECT_TIMEOUT_S, what="controller connected to the simulator")
        await http.start()
        # The command token on every request: with a token configured, reads need one too (issue 14).
        async with httpx.AsyncClient(base_url=f"http://127.0.0.1:{http.port}", timeout=20.0,
                                     headers=AUTH) as client:
            yield Remote(controller, http, client)
    finally:
        await http.close()
        await controller.close()
        sim.stop()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


async def test_every_route_reaches_the_controller_across_the_process(remote: Remote) -> None:
    client, controller = remote.client, remote.controller
    assert remote.http.pid is not None and remote.http.pid != os.getpid()

    first = (await client.get("/v1/state")).json()
    assert first["mode"] == "disabled" and first["link"]["connected"] is True

    async def advanced() -> bool:
        return bool((await client.get("/v1/state")).json()["sequence"] > first["sequence"])

    await wait_for(advanced, timeout=10.0, what="GET /v1/state to follow the controller's ticks")
    pose = (await client.get("/v1/pose")).json()
    assert pose["pose"]["z"] == pytest.approx(controller.geometry.home.position[2] * 1e3, abs=1.0)
    assert (await client.get("/healthz")).json() == {"status": "ok", "mode": "disabled", "connected": True}
    assert (await client.get("/readyz")).json() == {"status": "ready", "mode": "disabled", "connected": True}
    # The geometry went over once, at start; the stateless kinematics are calls the daemon solves with it.
    assert (await client.get("/v1/geometry")).json()["home"]["z"] == pytest.approx(pose["pose"]["z"], abs=1.0)
    inverse = await client.post("/v1/kinematics/inverse", json={"pose": HOME})
    assert inverse.status_code == 200 and len(inverse.json()["joints"]) == 6
    forward = await client.post("/v1/kinematics/forward", json={"drive_angles": inverse.json()["drive_angles"]})
    assert forward.status_code == 200 and forward.json()["pose"]["z"] == pytest.approx(HOME["z"], abs=1e-6)
    unreachable = await client.post("/v1/kinematics/inverse", json={"pose": {**HOME, "z": 400.0}})
    assert unreachable.status_code == 422 and unreachable.json()["detail"]["error"] == "unreachable"
    diverged = await client.post("/v1/kinematics/forward", json={"drive_angles": [75.0, -75.0] * 3,
                                                                   "seed": {**HOME, "z": 93.0}})
    assert diverged.status_code == 422 and diverged.json()["detail"]["error"] == "fk_diverged"

    # Refusals keep their status and body: the daemon makes each a `Refusal`, which the HTTP process renders.
    no_token = {"Authorization": ""}  # the client sends AUTH unless told otherwise
    assert (await client.post("/v1/enable", headers=no_token)).status_code == 401  # the token is checked there too
    refused = await client.post("/v1/goal", json={"pose": HOME}, headers=AUTH)
    assert refused.status_code == 409 and refused.json()["detail"]["error"] == "not_enabled"

    enabled = await client.post("/v1/enable", headers=AUTH)
    assert enabled.status_code == 200 and enabled.json() == {"mode": "enabled"}
    assert controller.mode is Mode.ENABLED

    far = await client.post("/v1/goal", json={"pose": {**HOME, "x": 500.0}}, headers=AUTH)
    assert far.status_code == 422
    detail = far.json()["detail"]
    assert detail["error"] == "unreachable" and detail["arms"] and 0 < detail["at"] <= 1
    assert all(reason.startswith(f"arm {arm}:") for arm, reason in zip(detail["arms"], detail["reasons"], strict=True))
    too_fast = await client.post("/v1/goal", json={"pose": {**HOME, "x": 20.0}, "duration": 0.01}, headers=AUTH)
    assert too_fast.status_code == 422 and too_fast.json()["detail"]["error"] == "too_fast"
    assert controller.mode is Mode.ENABLED  # nothing of the refused goals reached the controller's path

    accepted = await client.post("/v1/goal", json={"pose": {**HOME, "x": 5.0}}, headers=AUTH)
    assert accepted.status_code == 202, accepted.text
    goal = accepted.json()
    assert goal["duration"] > 0
    assert controller.snapshot().goal is not None and controller.snapshot().goal.id == goal["id"]  # type: ignore[union-attr]

    metrics = await client.get("/metrics")
    assert metrics.status_code == 200 and 'hexapod_info{robot="remote-test"' in metrics.text

    disabled = await client.post("/v1/disable", headers=AUTH)
    assert disabled.json() == {"mode": "disabled"} and controller.mode is Mode.DISABLED


@pytest.mark.parametrize(
    ("sig", "what"),
    [(signal.SIGKILL, "dead"), (signal.SIGSTOP, "hung")],  # stopped, it answers no ping
    ids=["dead", "hung"],
)
async def test_a_dead_or_hung_http_process_is_replaced_on_the_same_port(
    remote: Remote, sig: signal.Signals, what: str
) -> None:
    old_pid, port = remote.http.pid, remote.http.port
    assert old_pid is not None
    os.kill(old_pid, sig)

    async def back() -> bool:
        if remote.http.restarts < 1:
            return False
        with contextlib.suppress(httpx.TransportError):
            return (await remote.client.get("/healthz")).status_code == 200
        return False

    await wait_for(back, timeout=30.0, what=f"the {what} HTTP process to be replaced and to answer")
    assert remote.http.port == port and remote.http.pid != old_pid and not _alive(old_pid)


async def test_the_http_process_ignores_sigterm_and_leaves_when_the_socket_closes(remote: Remote) -> None:
    pid = remote.http.pid
    assert pid is not None
    os.kill(pid, signal.SIGTERM)  # as `systemctl kill` would: the daemon decides the order
    await asyncio.sleep(0.5)
    assert (await remote.client.get("/healthz")).status_code == 200
    process = remote.http._process
    assert process is not None
    await remote.http.close()
    # Exit status 0: it left on its own when the socket closed, not killed after the 5 s grace.
    assert process.returncode == 0 and not _alive(pid)
    with pytest.raises(httpx.ConnectError):
        await remote.client.get("/healthz")


async def test_a_taken_port_is_an_oserror_naming_it() -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        http = HttpProcess(_config(port=port), _NoController(), Metrics().render_async)
        with pytest.raises(OSError, match=f"127.0.0.1:{port}"):
            await http.start()
        await http.close()


class _NoController:
    """Stands in where a test needs no controller call to succeed."""

    robot = "none"
    geometry = Geometry.default()

    def add_listener(self, **_: Any) -> Any:
        return lambda: None

    def snapshot(self) -> Any:
        raise FaultLatched("fault latched: mcu_watchdog: test")

    async def run_on_core(self, fn: Any) -> None:
        fn()

    async def read_snapshot(self) -> Any:
        return self.snapshot()

    async def enable(self) -> None:
        raise FaultLatched("fault latched: mcu_watchdog: test")

    async def disable(self) -> None: ...

    async def stop(self) -> None: ...

    async def reset(self) -> None: ...

    async def submit_goal(self, pose: Any, *, duration: float | None = None, relative: bool = False) -> Any: ...


@contextlib.asynccontextmanager
async def _pair(
    *, opened: bool = True
) -> AsyncIterator[tuple[RemoteController, asyncio.StreamReader, asyncio.StreamWriter]]:
    a, b = socket.socketpair()
    snapshots, snapshots_peer = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    reader, writer = await asyncio.open_unix_connection(sock=a)
    peer_reader, peer_writer = await asyncio.open_unix_connection(sock=b)
    remote = RemoteController(reader, writer, robot="r", geometry=views.geometry_dict(Geometry.default()),
                              snapshots=SnapshotReader(snapshots))
    if opened:
        remote.open()
    try:
        yield remote, peer_reader, peer_writer
    finally:
        writer.close()
        peer_writer.close()
        snapshots_peer.close()


async def test_no_call_reaches_the_daemon_before_the_worker_said_it_listens() -> None:
    """uvicorn accepts requests a moment before the worker sees it started; the daemon must hear `Listening`
    first, so such a request's call waits until `open()`."""
    async with _pair(opened=False) as (remote, peer_reader, peer_writer):
        runner = asyncio.create_task(remote.run(lambda message: None))
        early = asyncio.create_task(remote.render_metrics())
        with pytest.raises(TimeoutError):
            await asyncio.wait_for(peer_reader.readexactly(4), 0.3)
        remote.open()
        message = await read_message(peer_reader)
        assert message == Call(0, "render_metrics", {})
        send_message(peer_writer, CallResult(0, (b"page", "text/plain")))
        assert await early == (b"page", "text/plain")
        runner.cancel()
        await asyncio.gather(runner, return_exceptions=True)


async def test_a_lost_daemon_is_a_503_for_pending_and_later_requests() -> None:
    async with _pair() as (remote, peer_reader, peer_writer):
        runner = asyncio.create_task(remote.run(lambda message: None))
        pending = asyncio.create_task(remote.enable())
        await peer_reader.readexactly(4)  # the call went out; the daemon dies before answering
        peer_writer.close()
        await runner
        with pytest.raises(Unavailable, match="gone"):
            await pending
        app = create_app(remote)
        async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://127.0.0.1") as client:
            response = await client.get("/v1/state")
        assert response.status_code == 503 and response.json()["detail"]["error"] == "core_unavailable"


async def test_the_daemon_refuses_calls_outside_the_api() -> None:
    class Unpicklable(Exception):  # defined here: the HTTP process could not import it
        pass

    class Controller(_NoController):
        async def stop(self) -> None:
            raise Unpicklable("somewhere deep")

    http = HttpProcess(_config(), Controller(), Metrics().render_async)
    async with _pair() as (remote, peer_reader, peer_writer):
        http._writer = peer_writer  # the daemon's end, without a worker process
        serving = asyncio.create_task(http._serve(peer_reader))
        runner = asyncio.create_task(remote.run(lambda message: None))
        with pytest.raises(Refusal, match="unknown call 'close'") as unknown:
            await remote._call("close")
        assert unknown.value.status == 409
        # State reads are not calls on this channel: they take the snapshot channel, answered on the core.
        with pytest.raises(Refusal, match="unknown call 'read_state'"):
            await remote._call("read_state")
        with pytest.raises(Refusal, match="mcu_watchdog") as fault:  # a real call's refusal, as its answer
            await remote.enable()
        assert (fault.value.status, fault.value.detail["error"]) == (409, "fault_latched")
        # A foreign exception crosses as a RuntimeError naming it (the REST layer's 500), and the link survives.
        with pytest.raises(RuntimeError, match="Unpicklable: somewhere deep"):
            await remote.stop()
        with pytest.raises(Refusal, match="mcu_watchdog"):
            await remote.enable()
        # The kinematics are solved in the daemon, with the geometry it has: a refusal crosses with its fields.
        with pytest.raises(Refusal) as unreachable:
            await remote.inverse_kinematics({**HOME, "z": 400.0})
        assert unreachable.value.status == 422 and unreachable.value.detail["arms"] == [0, 1, 2, 3, 4, 5]
        serving.cancel()
        runner.cancel()
        await asyncio.gather(serving, runner, return_exceptions=True)


# ----------------------------------------------------------------------------------- what the process holds


def _memory_mb(pid: int) -> tuple[float, float]:
    """(RSS, PSS) of process ``pid`` in MiB: PSS shares each shared page among the processes mapping it."""
    fields = {}
    for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines()[1:]:
        key, value, *_ = line.split()
        fields[key.rstrip(":")] = int(value) / 1024
    return fields["Rss"], fields["Pss"]


def _mapped(pid: int, *names: str) -> list[str]:
    return sorted({line.split()[-1] for line in Path(f"/proc/{pid}/maps").read_text().splitlines()
                   if any(name in line for name in names)})


async def test_the_http_process_maps_no_numba_numpy_or_scipy_however_it_is_used(
    remote: Remote, record_property: pytest.RecordProperty
) -> None:
    client, pid = remote.client, remote.http.pid
    assert pid is not None
    # Everything that handled poses and solutions in the HTTP process: kinematics both ways and a refusal,
    # a goal and its refusals, the state with its poses, the measured pose, the geometry with its home pose.
    inverse = (await client.post("/v1/kinematics/inverse", json={"pose": {**HOME, "roll": 3.0}})).json()
    assert (await client.post("/v1/kinematics/forward", json={"drive_angles": inverse["drive_angles"]})).is_success
    assert (await client.post("/v1/kinematics/inverse", json={"pose": {**HOME, "z": 400.0}})).status_code == 422
    assert (await client.post("/v1/enable", headers=AUTH)).is_success
    assert (await client.post("/v1/goal", json={"pose": {**HOME, "x": 500.0}}, headers=AUTH)).status_code == 422
    too_fast = {"pose": {**HOME, "x": 20.0}, "duration": 0.01}
    assert (await client.post("/v1/goal", json=too_fast, headers=AUTH)).status_code == 422
    assert (await client.post("/v1/goal", json={"pose": {**HOME, "x": 3.0}}, headers=AUTH)).status_code == 202
    assert (await client.get("/v1/state")).json()["goal"] is not None
    assert (await client.get("/v1/pose")).is_success and (await client.get("/readyz")).is_success
    assert (await client.get("/v1/geometry")).is_success
    assert (await client.post("/v1/disable", headers=AUTH)).is_success
    assert (await client.get("/metrics")).is_success

    # The check can see them: this process, the daemon's side, maps them all.
    compiled = ("numba", "llvmlite", "_multiarray_umath", "scipy")
    assert all(_mapped(os.getpid(), name) for name in compiled)
    assert _mapped(pid, *compiled) == []
    rss, pss = _memory_mb(pid)
    record_property("http_process_rss_mb", round(rss, 1))
    record_property("http_process_pss_mb", round(pss, 1))
    print(f"HTTP process {pid}: RSS {rss:.1f} MiB, PSS {pss:.1f} MiB")  # for -rP; the figure is in docs/deploy.md


# ------------------------------------------------------------------------------------------ the version hello


def _newer_worker(trap: Path | None = None) -> tuple[str, ...]:
    """The worker as a newer install would start it: the real one with another version, or (with ``trap``) one
    that sends its hello and then a pickle that creates ``trap`` if the daemon ever unpickled it."""
    if trap is None:
        return ("-c", "import sys\nimport service.api.wire as wire\nwire.PACKAGE_VERSION = '9.9.9'\n"
                      "from service.api.worker import main\nsys.exit(main(sys.argv[1:]))\n")
    return ("-c", "import socket, sys\nfrom service.api.wire import CHANNEL, Hello, encode_hello\n"
                  "sock = socket.socket(fileno=int(sys.argv[1]))\n"
                  f"sock.sendall(encode_hello(Hello('9.9.9', CHANNEL)) + {trap_frame(trap)!r})\n"
                  "while sock.recv(4096):\n    pass\n")


async def test_an_http_process_of_another_install_is_refused_and_nothing_of_it_unpickled(tmp_path: Path) -> None:
    trap = tmp_path / "unpickled"
    http = HttpProcess(_config(), _NoController(), Metrics().render_async)
    http.worker_command = _newer_worker(trap)
    try:
        with pytest.raises(VersionMismatch) as refused:
            await http.start()
    finally:
        await http.close()
    assert f"runs hexapod 9.9.9 (channel {CHANNEL}), this process hexapod {PACKAGE_VERSION}" in str(refused.value)
    assert not trap.exists()


async def test_a_restart_from_a_newer_install_is_refused_with_both_versions_until_they_agree(
    remote: Remote, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.ERROR, logger="service.api.supervisor")
    pid = remote.http.pid
    assert pid is not None
    remote.http.worker_command = _newer_worker()  # an upgrade replaced the files; then the HTTP process dies
    os.kill(pid, signal.SIGKILL)

    def refusals() -> list[logging.LogRecord]:
        return [r for r in caplog.records if "runs hexapod 9.9.9" in r.getMessage()]

    async def refused() -> bool:
        return bool(refusals())

    await wait_for(refused, timeout=60.0, what="the daemon to refuse the newer HTTP process")
    record = refusals()[0]
    assert record.levelno == logging.ERROR and f"this process hexapod {PACKAGE_VERSION}" in record.getMessage()
    assert remote.http.restarts == 0

    remote.http.worker_command = HttpProcess.worker_command  # the versions agree again

    async def back() -> bool:
        if remote.http.restarts < 1:
            return False
        with contextlib.suppress(httpx.TransportError):
            return (await remote.client.get("/readyz")).status_code == 200
        return False

    await wait_for(back, timeout=60.0, what="an HTTP process of the same install to be started and to answer")


# ------------------------------------------------------------------------------------------ the snapshot channel


async def test_state_reads_are_served_on_the_core_thread_not_by_the_main_channel(
    remote: Remote, monkeypatch: pytest.MonkeyPatch
) -> None:
    controller, server = remote.controller, remote.http._snapshot_server
    assert server is not None
    threads: set[int] = set()

    def snapshot() -> Any:
        threads.add(threading.get_ident())
        return controller.snapshot()

    async def not_here() -> Any:
        raise AssertionError("a state read went over the main channel")

    monkeypatch.setattr(server, "_snapshot", snapshot)
    monkeypatch.setattr(controller, "read_snapshot", not_here)
    replies = await asyncio.gather(*(remote.client.get(path) for path in ("/v1/state", "/v1/pose", "/healthz") * 5))
    assert [r.status_code for r in replies] == [200] * 15
    core: list[int] = []
    await controller.run_on_core(lambda: core.append(threading.get_ident()))
    assert threads == set(core) != {threading.get_ident()}


async def test_a_new_http_process_gets_a_new_snapshot_channel(remote: Remote) -> None:
    first = remote.http._snapshot_server
    assert first is not None and (await remote.client.get("/v1/state")).status_code == 200
    pid = remote.http.pid
    assert pid is not None
    os.kill(pid, signal.SIGKILL)

    async def replaced() -> bool:
        if remote.http.pid == pid or remote.http.restarts == 0:
            return False
        with contextlib.suppress(httpx.HTTPError):
            return (await remote.client.get("/v1/state")).status_code == 200
        return False

    await wait_for(replaced, timeout=30.0, what="a new HTTP process serving state reads")
    assert remote.http._snapshot_server is not first and first._sock.fileno() == -1  # the old one is closed
