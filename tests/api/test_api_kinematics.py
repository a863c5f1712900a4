"""The REST API end to end: a real uvicorn server on 127.0.0.1, the real controller, the simulated STM32 on a pty
(the `daemon` fixtures, tests/api/conftest.py). Every request goes over a real TCP socket through httpx; waits are
bounded polls with generous deadlines, and no assertion is about how fast anything is.

Here, the stateless kinematics: inverse then forward round trip, and their refusals.
"""

from __future__ import annotations

import pytest

from tests.api.conftest import Daemon
from tests.api.rest_helpers import AXES, home


async def test_inverse_then_forward_round_trip(daemon: Daemon) -> None:
    start = await home(daemon.client)
    r = await daemon.client.post("/v1/kinematics/inverse", json={"pose": start})
    assert r.status_code == 200, r.text
    ik = r.json()
    assert len(ik["drive_angles"]) == 6
    assert len(ik["joints"]) == 6 and all(len(arm) == 3 for arm in ik["joints"])
    assert [arm[0] for arm in ik["joints"]] == pytest.approx(ik["drive_angles"], abs=1e-12)
    # Home is where the cranks are level: every drive angle near 0°, within the ±80° limits.
    assert all(abs(a) < 80.0 for a in ik["drive_angles"])

    tilted = {**start, "x": start["x"] + 5.0, "roll": 4.0, "yaw": -6.0}
    ik2 = (await daemon.client.post("/v1/kinematics/inverse", json={"pose": tilted})).json()
    r = await daemon.client.post("/v1/kinematics/forward", json={"drive_angles": ik2["drive_angles"]})
    assert r.status_code == 200, r.text
    fk = r.json()
    assert fk["residual_mm"] < 1e-6
    for k in AXES[:3]:
        assert fk["pose"][k] == pytest.approx(tilted[k], abs=1e-6)
    for k in AXES[3:]:
        assert fk["pose"][k] == pytest.approx(tilted[k], abs=1e-6)
    seeded = await daemon.client.post(
        "/v1/kinematics/forward", json={"drive_angles": ik2["drive_angles"], "seed": tilted}
    )
    assert seeded.status_code == 200
    assert seeded.json()["iterations"] <= fk["iterations"]


async def test_kinematics_refusals(daemon: Daemon) -> None:
    start = await home(daemon.client)
    r = await daemon.client.post("/v1/kinematics/inverse", json={"pose": {**start, "z": start["z"] + 200.0}})
    assert r.status_code == 422
    detail = r.json()["detail"]
    assert detail["error"] == "unreachable"
    assert detail["arms"] and all(f"arm {a}" in t for a, t in zip(detail["arms"], detail["reasons"], strict=True))
    r = await daemon.client.post("/v1/kinematics/forward", json={"drive_angles": [0.0] * 5})
    assert r.status_code == 422
    assert r.json()["detail"]["errors"][0]["loc"][-1] == "drive_angles"
    r = await daemon.client.post(
        "/v1/kinematics/forward",
        content='{"drive_angles": [0, 0, NaN, 0, 0, 0]}',
        headers={"Content-Type": "application/json"},
    )
    assert r.status_code == 422
    assert r.json()["detail"]["errors"][0]["loc"][:2] == ["body", "drive_angles"]
    # Angles the rods cannot close for, seeded far away: forward must refuse rather than return a wrong pose.
    r = await daemon.client.post(
        "/v1/kinematics/forward",
        json={"drive_angles": [75.0, -75.0, 75.0, -75.0, 75.0, -75.0], "seed": {**start, "z": start["z"] - 60}},
    )
    assert r.status_code == 422, r.text
    assert r.json()["detail"]["error"] == "fk_diverged"
