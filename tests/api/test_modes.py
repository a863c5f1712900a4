"""The API while the robot cannot move: no link at all, and a latched fault; /healthz against /readyz. Real controller,
real server."""

from __future__ import annotations

from collections.abc import AsyncIterator

import httpx
import pytest

from kinematics import Geometry
from service.api import create_app
from service.calibration import Calibration
from service.controller import Controller
from service.trajectory import MotionLimits
from tests.api.conftest import SETTINGS, Daemon, wait_for
from tests.api.server import serve


@pytest.fixture
async def disconnected(tmp_path_factory: pytest.TempPathFactory) -> AsyncIterator[httpx.AsyncClient]:
    # A serial device that does not exist: the controller keeps retrying with backoff and stays disconnected.
    missing = tmp_path_factory.mktemp("dev") / "ttyACM-none"
    controller = Controller(
        str(missing),
        geometry=Geometry.default(),
        calibration=Calibration.default(),
        limits=MotionLimits(),
        settings=SETTINGS,
    )
    await controller.start()
    try:
        async with serve(create_app(controller)) as url, httpx.AsyncClient(base_url=url, timeout=20.0) as client:
            yield client
    finally:
        await controller.close()


async def test_disconnected_daemon_answers_without_a_robot(disconnected: httpx.AsyncClient) -> None:
    client = disconnected
    state = (await client.get("/v1/state")).json()
    assert state["mode"] == "disconnected"
    assert state["link"]["connected"] is False
    assert state["measured"] is None
    r = await client.get("/v1/pose")
    assert r.status_code == 503
    assert r.json()["detail"]["error"] == "no_measurement"
    assert "disconnected" in r.json()["detail"]["message"]
    assert (await client.get("/healthz")).json() == {"status": "ok", "mode": "disconnected", "connected": False}
    r = await client.post("/v1/enable")
    assert r.status_code == 409
    assert r.json()["detail"]["error"] == "not_connected"
    assert "ttyACM-none" in r.json()["detail"]["message"]
    # Nothing latched: reset has nothing to clear and reports the mode unchanged.
    assert (await client.post("/v1/reset")).json() == {"mode": "disconnected"}
    home = (await client.get("/v1/geometry")).json()["home"]
    r = await client.post("/v1/goal", json={"pose": home})
    assert r.status_code == 409
    assert r.json()["detail"]["error"] == "not_connected"
    # Kinematics needs only the geometry, so it works with no robot attached.
    assert (await client.post("/v1/kinematics/inverse", json={"pose": home})).status_code == 200
    assert (await client.post("/v1/disable")).json() == {"mode": "disconnected"}


async def test_disconnected_is_alive_but_not_ready(disconnected: httpx.AsyncClient) -> None:
    alive = await disconnected.get("/healthz")
    assert alive.status_code == 200 and alive.json()["mode"] == "disconnected"
    ready = await disconnected.get("/readyz")
    assert ready.status_code == 503
    detail = ready.json()["detail"]
    assert detail["error"] == "not_ready" and detail["mode"] == "disconnected"
    assert "link to the MCU is down" in detail["message"]


async def test_readiness_follows_a_latched_fault_and_its_reset(daemon: Daemon) -> None:
    client = daemon.client
    ready = await client.get("/readyz")
    assert ready.status_code == 200, ready.text
    assert ready.json() == {"status": "ready", "mode": "disabled", "connected": True}
    assert (await client.post("/v1/enable")).status_code == 200
    daemon.sim.faults.silent = True  # the MCU goes quiet: a stale-MCU fault latches
    try:

        async def faulted() -> bool:
            return (await client.get("/v1/state")).json()["fault"] is not None

        await wait_for(faulted, timeout=20.0, what="a stale-MCU fault")
    finally:
        daemon.sim.faults.silent = False
    fault = (await client.get("/v1/state")).json()["fault"]
    not_ready = await client.get("/readyz")
    assert not_ready.status_code == 503
    detail = not_ready.json()["detail"]
    assert detail["error"] == "not_ready" and detail["mode"] == "fault"
    assert f"fault latched: {fault['code']}" in detail["message"] and "/v1/reset" in detail["message"]
    # Liveness is not readiness: the daemon runs, and says which mode it is in.
    alive = await client.get("/healthz")
    assert alive.status_code == 200 and alive.json()["mode"] == "fault"

    async def reset_and_ready() -> bool:
        await client.post("/v1/reset")  # refused (not_connected) while the link re-establishes
        return (await client.get("/readyz")).status_code == 200

    await wait_for(reset_and_ready, timeout=20.0, what="ready again after the reset")


async def test_latched_fault_is_reported_refused_and_reset(daemon: Daemon) -> None:
    client = daemon.client
    assert (await client.post("/v1/enable")).status_code == 200
    # The MCU goes quiet for longer than the staleness limit: the controller must latch a fault.
    daemon.sim.faults.silent = True
    try:

        async def faulted() -> bool:
            return (await client.get("/v1/state")).json()["mode"] == "fault"

        await wait_for(faulted, timeout=20.0, what="a stale-MCU fault")
    finally:
        daemon.sim.faults.silent = False
    state = (await client.get("/v1/state")).json()
    assert state["fault"]["code"]
    assert state["fault"]["message"]
    r = await client.post("/v1/enable")
    assert r.status_code == 409
    assert r.json()["detail"]["error"] == "fault_latched"
    home = (await client.get("/v1/geometry")).json()["home"]
    r = await client.post("/v1/goal", json={"pose": home})
    assert r.status_code == 409
    assert r.json()["detail"]["error"] == "fault_latched"

    async def reset_done() -> bool:
        r = await client.post("/v1/reset")
        return r.status_code == 200 and r.json()["mode"] == "disabled"

    # The link may be re-establishing after the silence; reset is refused (not_connected) until it is back.
    await wait_for(reset_done, timeout=20.0, what="reset clears the fault")
    state = (await client.get("/v1/state")).json()
    assert state["fault"] is None
    assert (await client.post("/v1/enable")).json()["mode"] == "enabled"
