"""The REST API end to end: a real uvicorn server on 127.0.0.1, the real controller, the simulated STM32 on a pty
(the `daemon` fixtures, tests/api/conftest.py). Every request goes over a real TCP socket through httpx; waits are
bounded polls with generous deadlines, and no assertion is about how fast anything is.

Here, the readings: /v1/state with every field the controller reports, /healthz, /v1/geometry, and /v1/pose
going on while the drives are off.
"""

from __future__ import annotations

import pytest

from service.views import state_dict
from tests.api.conftest import Daemon, wait_for
from tests.api.rest_helpers import HOME_Z_RANGE_MM, enable, measured_pose


async def test_state_reports_link_loop_and_measurement(daemon: Daemon) -> None:
    r = await daemon.client.get("/v1/state")
    assert r.status_code == 200
    s = r.json()
    assert s["mode"] == "disabled"
    assert s["link"]["connected"] is True
    assert s["link"]["frames_rx"] > 0
    assert s["link"]["crc_errors"] == 0
    assert s["loop"]["target_rate_hz"] > 0
    assert s["fault"] is None
    assert s["goal"] is None
    z = s["measured"]["pose"]["z"]
    assert HOME_Z_RANGE_MM[0] < z < HOME_Z_RANGE_MM[1], "measured pose must be in mm, near the home height"
    assert len(s["measured"]["drive_angles"]) == 6


async def test_state_response_carries_every_field_the_controller_reports(daemon: Daemon) -> None:
    # The response model filters silently: a field added to the views but not to the schema would vanish.
    def keys(d: object, prefix: str = "") -> set[str]:
        if not isinstance(d, dict):
            return set()
        out = set()
        for k, v in d.items():
            out.add(prefix + k)
            out |= keys(v, prefix + k + ".")
        return out

    expected = keys(state_dict(daemon.controller.snapshot()))
    r = await daemon.client.get("/v1/state")
    assert expected - keys(r.json()) == set()
    assert {"loop.missed", "loop.latency_p99_us", "mcu_time_us"} <= keys(r.json())


async def test_healthz_and_geometry(daemon: Daemon) -> None:
    r = await daemon.client.get("/healthz")
    assert r.status_code == 200
    assert r.json() == {"status": "ok", "mode": "disabled", "connected": True}
    g = (await daemon.client.get("/v1/geometry")).json()
    # The default bench robot, in mm/deg as in its TOML file.
    assert g["rod_length"] == pytest.approx(140.0) or g["rod_length"] == pytest.approx([140.0] * 6)
    assert g["crank_length"] == pytest.approx(30.0) or g["crank_length"] == pytest.approx([30.0] * 6)
    assert g["drive_limits"] == pytest.approx([-80.0, 80.0])
    assert HOME_Z_RANGE_MM[0] < g["home"]["z"] < HOME_Z_RANGE_MM[1]


async def test_disabled_robot_keeps_reporting_measured_poses(daemon: Daemon) -> None:
    await enable(daemon.client)
    assert (await daemon.client.post("/v1/disable")).json()["mode"] == "disabled"
    first = await measured_pose(daemon.client)
    assert first["mode"] == "disabled"
    assert first["residual_mm"] < 1e-3
    assert first["iterations"] >= 0

    async def advanced() -> bool:
        return (await measured_pose(daemon.client))["sequence"] > first["sequence"] + 10

    await wait_for(advanced, timeout=20.0, what="/v1/pose sequence advances while disabled")
    later = await measured_pose(daemon.client)
    assert later["stamp"] > first["stamp"]
