"""The REST API in its own process (`service.daemon.HttpProcess`, `service.api.client`, `service.api.worker`): a
real worker process, a real uvicorn in it, the real controller in this process on the simulated STM32 over a pty,
and httpx over loopback TCP (the `remote` fixture, tests/api/conftest.py).

Here, the calls across the process boundary: every call reaches the controller, every refusal keeps its status and
body, the token is enforced there, no call goes out before the worker listens, a lost daemon is a 503, and the
daemon refuses calls outside the API. The process's life is in test_remote_lifecycle.py, what it maps in
test_remote_memory.py, the version hello in test_remote_versions.py and the snapshot channel in
test_remote_snapshots.py (the channel's definitions in test_wire.py and test_snapshots.py).
"""

from __future__ import annotations

import asyncio
import os

import httpx
import pytest

from service.api import create_app
from service.api.contract import Refusal, Unavailable
from service.api.wire import Call, CallResult, read_message, send_message
from service.daemon import HttpProcess
from service.metrics import Metrics
from service.model import Mode
from tests.api.conftest import AUTH, Remote, remote_config, wait_for
from tests.api.remote_process import HOME, NoController, channel_pair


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


async def test_no_call_reaches_the_daemon_before_the_worker_said_it_listens() -> None:
    """uvicorn accepts requests a moment before the worker sees it started; the daemon must hear `Listening`
    first, so such a request's call waits until `open()`."""
    async with channel_pair(opened=False) as (remote, peer_reader, peer_writer):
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
    async with channel_pair() as (remote, peer_reader, peer_writer):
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

    class Controller(NoController):
        async def stop(self) -> None:
            raise Unpicklable("somewhere deep")

    http = HttpProcess(remote_config(), Controller(), Metrics().render_async)
    async with channel_pair() as (remote, peer_reader, peer_writer):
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
