"""The REST API in its own process (`service.api.remote`): a real worker process, a real uvicorn in it, the real
controller in this process on the simulated STM32 over a pty, and httpx over loopback TCP.

What is checked is what crossing the process boundary could break: every call reaches the controller, every
refusal keeps its status and body, the token is enforced there, a dead worker comes back on the same port, the
worker ignores SIGTERM and leaves when the daemon closes the socket, and a lost daemon is a 503.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import os
import pickle
import signal
import socket
import threading
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Any

import httpx
import pytest

from kinematics import Geometry, UnreachablePose
from service.api import create_app
from service.api.remote import (
    HttpProcess,
    RemoteController,
    SnapshotReader,
    SnapshotServer,
    WorkerConfig,
    pack_exception,
    read_message,
    send_message,
    unpack_exception,
)
from service.calibration import Calibration
from service.controller import Controller
from service.metrics import Metrics
from service.model import ControllerError, CoreUnavailable, FaultLatched, Mode
from service.reconnect import Backoff
from service.sim import PtySimulator
from service.trajectory import GoalTooFast, InvalidGoal, MotionLimits, PathRefused
from tests.api.conftest import CONNECT_TIMEOUT_S, SETTINGS, TOKEN, wait_for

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
async def remote(request: pytest.FixtureRequest) -> AsyncIterator[Remote]:
    # As the daemon runs it: the core on its own thread, state reads on the snapshot channel. A test may ask
    # for the main channel instead (the fallback without a snapshot source) with indirect parametrization.
    channel = getattr(request, "param", "snapshot channel")
    sim = PtySimulator().start()
    controller = Controller(sim.port, geometry=Geometry.default(), calibration=Calibration.default(),
                            limits=MotionLimits(), settings=SETTINGS)
    http = HttpProcess(_config(), controller, Metrics(robot="remote-test").render_async,
                       snapshots=controller if channel == "snapshot channel" else None,
                       backoff=Backoff(minimum=0.05, maximum=0.2), ping_interval=0.1, ping_timeout=1.5)
    try:
        await controller.start(own_thread=True)

        async def connected() -> bool:
            return controller.mode is Mode.DISABLED and controller.snapshot().measured is not None

        await wait_for(connected, timeout=CONNECT_TIMEOUT_S, what="controller connected to the simulator")
        await http.start()
        async with httpx.AsyncClient(base_url=f"http://127.0.0.1:{http.port}", timeout=20.0) as client:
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


@pytest.mark.parametrize("remote", ["snapshot channel", "main channel"], indirect=True)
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
    # The geometry went over once, at start; the stateless kinematics run on it in the HTTP process.
    assert (await client.get("/v1/geometry")).json()["home"]["z"] == pytest.approx(pose["pose"]["z"], abs=1.0)
    inverse = await client.post("/v1/kinematics/inverse", json={"pose": HOME})
    assert inverse.status_code == 200 and len(inverse.json()["joints"]) == 6

    # Refusals keep their status and body: the controller's exception is rebuilt in the HTTP process.
    assert (await client.post("/v1/enable")).status_code == 401  # the token is checked there too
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

    async def read_snapshot(self) -> Any:
        raise FaultLatched("fault latched: mcu_watchdog: test")

    async def enable(self) -> None: ...

    async def disable(self) -> None: ...

    async def stop(self) -> None: ...

    async def reset(self) -> None: ...

    async def submit_goal(self, pose: Any, *, duration: float | None = None, relative: bool = False) -> Any: ...


@contextlib.asynccontextmanager
async def _pair(
    *, opened: bool = True
) -> AsyncIterator[tuple[RemoteController, asyncio.StreamReader, asyncio.StreamWriter]]:
    a, b = socket.socketpair()
    reader, writer = await asyncio.open_unix_connection(sock=a)
    peer_reader, peer_writer = await asyncio.open_unix_connection(sock=b)
    remote = RemoteController(reader, writer, robot="r", geometry=Geometry.default())
    if opened:
        remote.open()
    try:
        yield remote, peer_reader, peer_writer
    finally:
        writer.close()
        peer_writer.close()


async def test_no_call_reaches_the_daemon_before_the_worker_said_it_listens() -> None:
    """uvicorn accepts requests a moment before the worker sees it started; the daemon must hear
    ("listening", port) first, so such a request's call waits until `open()`."""
    async with _pair(opened=False) as (remote, peer_reader, peer_writer):
        runner = asyncio.create_task(remote.run(lambda message: None))
        early = asyncio.create_task(remote.read_snapshot())
        with pytest.raises(TimeoutError):
            await asyncio.wait_for(peer_reader.readexactly(4), 0.3)
        remote.open()
        message = await read_message(peer_reader)
        assert message is not None and message[:3] == ("call", 0, "read_snapshot")
        send_message(peer_writer, ("result", 0, "snapshot"))
        assert await early == "snapshot"
        runner.cancel()
        await asyncio.gather(runner, return_exceptions=True)


async def test_a_lost_daemon_is_a_503_for_pending_and_later_requests() -> None:
    async with _pair() as (remote, peer_reader, peer_writer):
        runner = asyncio.create_task(remote.run(lambda message: None))
        pending = asyncio.create_task(remote.enable())
        await peer_reader.readexactly(4)  # the call went out; the daemon dies before answering
        peer_writer.close()
        await runner
        with pytest.raises(CoreUnavailable, match="gone"):
            await pending
        app = create_app(remote)
        async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://t") as client:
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
        with pytest.raises(ControllerError, match="unknown call 'close'"):
            await remote._call("close")
        with pytest.raises(FaultLatched, match="mcu_watchdog"):  # a real call's refusal, rebuilt
            await remote.read_snapshot()
        # A foreign exception crosses as a RuntimeError naming it (the REST layer's 500), and the link survives.
        with pytest.raises(RuntimeError, match="Unpicklable: somewhere deep"):
            await remote.stop()
        with pytest.raises(FaultLatched):
            await remote.read_snapshot()
        serving.cancel()
        runner.cancel()
        await asyncio.gather(serving, runner, return_exceptions=True)


@pytest.mark.parametrize(
    "exc",
    [
        PathRefused("unreachable", [2, 5], ["arm 2: rod too short", "arm 5: rod too short"], 0.25),
        GoalTooFast("linear_accel_mm_s2", 0.01, 0.3),
        InvalidGoal("pose.x", float("nan")),
        UnreachablePose((1,), ("arm 1: drive limit",)),
        FaultLatched("fault latched: tracking_error: arm 3"),
    ],
    ids=lambda exc: type(exc).__name__,
)
def test_exceptions_cross_with_their_type_message_and_fields(exc: Exception) -> None:
    import pickle

    back = unpack_exception(pickle.loads(pickle.dumps(pack_exception(exc))))
    assert type(back) is type(exc) and str(back) == str(exc)
    assert {k: repr(v) for k, v in vars(back).items()} == {k: repr(v) for k, v in vars(exc).items()}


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
    core = controller._thread
    assert core is not None and threads == {core.ident} != {threading.get_ident()}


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


@contextlib.asynccontextmanager
async def _channel(snapshot: Any) -> AsyncIterator[tuple[SnapshotReader, SnapshotServer]]:
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    server, reader = SnapshotServer(ours, snapshot), SnapshotReader(theirs)
    server.start()
    reader.start()
    try:
        yield reader, server
    finally:
        server.close()
        reader.close()


async def test_snapshot_replies_find_their_requests() -> None:
    count = itertools.count()
    async with _channel(lambda: {"n": next(count)}) as (reader, _server):
        replies = await asyncio.gather(*(reader.read(timeout=5.0) for _ in range(40)))
    assert sorted(r["n"] for r in replies) == list(range(40))  # type: ignore[index]


async def test_a_snapshot_that_fails_is_a_503_for_that_read_only() -> None:
    fail = [True]

    def snapshot() -> Any:
        if fail[0]:
            fail[0] = False
            raise RuntimeError("no snapshot")
        return "fine"

    async with _channel(snapshot) as (reader, _server):
        with pytest.raises(CoreUnavailable, match="did not answer"):
            await reader.read(timeout=0.2)
        assert await reader.read(timeout=5.0) == "fine"


async def test_a_late_reply_is_dropped_and_the_next_read_gets_its_own() -> None:
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    reader = SnapshotReader(theirs)
    reader.start()
    try:
        with pytest.raises(CoreUnavailable):
            await reader.read(timeout=0.05)  # nobody answers request 0
        late = ours.recv(64)
        ours.send(late + pickle.dumps("stale"))
        pending = asyncio.create_task(reader.read(timeout=5.0))
        await asyncio.sleep(0.05)
        request = ours.recv(64)
        assert request != late
        ours.send(request + pickle.dumps("fresh"))
        assert await pending == "fresh"
    finally:
        reader.close()
        ours.close()


async def test_a_closed_channel_fails_reads_at_once() -> None:
    async with _channel(lambda: "x") as (reader, server):
        pending = asyncio.create_task(reader.read(timeout=30.0))
        await asyncio.sleep(0)
        server.close()  # the daemon's end goes: the pending read and later ones fail now, not in 30 s
        async with asyncio.timeout(5.0):
            with pytest.raises(CoreUnavailable, match="gone"):
                await pending
            with pytest.raises(CoreUnavailable, match="gone"):
                await reader.read()


async def test_a_read_on_a_channel_whose_daemon_end_closed_fails_at_once() -> None:
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    reader = SnapshotReader(theirs)
    reader.start()
    ours.close()  # before the loop has seen the end of the stream: the request's own send fails
    async with asyncio.timeout(5.0):
        with pytest.raises(CoreUnavailable, match="gone"):
            await reader.read()
