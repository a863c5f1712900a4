"""The REST API end to end: a real uvicorn server on 127.0.0.1, the real controller, the simulated STM32 on a pty
(the `daemon` fixtures, tests/api/conftest.py). Every request goes over a real TCP socket through httpx; waits are
bounded polls with generous deadlines, and no assertion is about how fast anything is.

Here, motion: goals absolute and relative reached within tolerance, their refusals (not enabled, unreachable,
too fast, an invalid body naming its field), the longest duration, and the commands' answers (enable, stop, disable,
reset).
"""

from __future__ import annotations

import pytest

from tests.api.conftest import Daemon, wait_for
from tests.api.rest_helpers import POSITION_TOL_MM, enable, home, measured_pose, pose_close


async def test_goal_arrives_within_tolerance(daemon: Daemon) -> None:
    await enable(daemon.client)
    start = await home(daemon.client)
    goal = {**start, "x": start["x"] + 8.0, "y": start["y"] - 5.0, "z": start["z"] + 4.0, "roll": 3.0, "yaw": -4.0}
    r = await daemon.client.post("/v1/goal", json={"pose": goal, "duration": 0.8})
    assert r.status_code == 202, r.text
    accepted = r.json()
    assert isinstance(accepted["id"], str) and accepted["id"]
    assert accepted["duration"] == pytest.approx(0.8, rel=1e-6)

    state = (await daemon.client.get("/v1/state")).json()
    assert state["goal"] is None or state["goal"]["id"] == accepted["id"]

    async def arrived() -> bool:
        return bool(pose_close((await measured_pose(daemon.client))["pose"], goal))

    await wait_for(arrived, timeout=30.0, what="measured pose within 0.5 mm / 0.1° of the goal")
    state = (await daemon.client.get("/v1/state")).json()
    assert state["mode"] == "enabled"
    assert pose_close(state["commanded"]["pose"], goal)


async def test_relative_goal_adds_to_the_current_goal(daemon: Daemon) -> None:
    await enable(daemon.client)
    start = (await measured_pose(daemon.client))["pose"]
    delta = {"x": 0.0, "y": 6.0, "z": -3.0, "roll": 0.0, "pitch": 0.0, "yaw": 0.0}
    r = await daemon.client.post("/v1/goal", json={"pose": delta, "relative": True})
    assert r.status_code == 202, r.text
    expected = {**start, "y": start["y"] + 6.0, "z": start["z"] - 3.0}

    async def arrived() -> bool:
        return pose_close((await measured_pose(daemon.client))["pose"], expected)

    await wait_for(arrived, timeout=30.0, what="relative goal reached")


async def test_goal_refused_when_not_enabled(daemon: Daemon) -> None:
    r = await daemon.client.post("/v1/goal", json={"pose": await home(daemon.client)})
    assert r.status_code == 409
    detail = r.json()["detail"]
    assert detail["error"] == "not_enabled"
    assert detail["message"]


async def test_unreachable_goal_names_arms_reasons_and_where(daemon: Daemon) -> None:
    await enable(daemon.client)
    start = await home(daemon.client)
    before = (await daemon.client.get("/v1/state")).json()["commanded"]
    far = {**start, "z": start["z"] + 150.0}
    r = await daemon.client.post("/v1/goal", json={"pose": far})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert detail["error"] in ("unreachable", "drive_limit")
    assert detail["arms"] and all(isinstance(a, int) and 0 <= a < 6 for a in detail["arms"])
    assert len(detail["reasons"]) == len(detail["arms"])
    assert all(f"arm {a}" in reason for a, reason in zip(detail["arms"], detail["reasons"], strict=True))
    # Going straight up 150 mm, the first failing sample is strictly inside the path, not at the start.
    assert 0.0 < detail["at"] <= 1.0
    after = (await daemon.client.get("/v1/state")).json()
    assert after["goal"] is None, "a refused goal must not start"
    if before is not None:
        assert pose_close(after["commanded"]["pose"], before["pose"])


async def test_goal_too_fast_names_the_limit(daemon: Daemon) -> None:
    await enable(daemon.client)
    start = await home(daemon.client)
    r = await daemon.client.post("/v1/goal", json={"pose": {**start, "x": start["x"] + 15.0}, "duration": 0.001})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert detail["error"] == "too_fast"
    assert detail["limit"]
    assert detail["minimum_duration"] is None or detail["minimum_duration"] > 0.001


async def test_a_goal_of_the_longest_duration_is_accepted_without_exhausting_the_daemon(daemon: Daemon) -> None:
    # 3600 s: sampling every check step would be 720 000 IK samples; the check takes a bounded number.
    await enable(daemon.client)
    start = await home(daemon.client)
    r = await daemon.client.post("/v1/goal", json={"pose": {**start, "x": start["x"] + 5.0}, "duration": 1e9})
    assert r.status_code == 422 and "3600" in r.json()["detail"]["message"], r.text
    r = await daemon.client.post("/v1/goal", json={"pose": {**start, "x": start["x"] + 5.0}, "duration": 3600})
    assert r.status_code == 202, r.text
    assert r.json()["duration"] == 3600.0
    assert (await daemon.client.get("/v1/state")).json()["mode"] == "moving"
    # And the robot can be given another goal at once: the long one is replaced like any other.
    r = await daemon.client.post("/v1/goal", json={"pose": {**start, "x": start["x"] + 2.0}})
    assert r.status_code == 202, r.text


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ('{"pose": {"x": NaN, "y": 0, "z": 150, "roll": 0, "pitch": 0, "yaw": 0}}', "x"),
        ('{"pose": {"x": 0, "y": Infinity, "z": 150, "roll": 0, "pitch": 0, "yaw": 0}}', "y"),
        ('{"pose": {"x": 0, "y": 0, "z": -Infinity, "roll": 0, "pitch": 0, "yaw": 0}}', "z"),
        ('{"pose": {"x": 0, "y": 0, "z": 150, "roll": 1e999, "pitch": 0, "yaw": 0}}', "roll"),
        ('{"pose": {"x": 0, "y": 0, "z": 150, "roll": 0, "yaw": 0}}', "pitch"),
        ('{"pose": {"x": 0, "y": 0, "z": 150, "roll": 0, "pitch": 0, "yaw": "left"}}', "yaw"),
        ('{"pose": {"x": 0, "y": 0, "z": 150, "roll": 0, "pitch": 0, "yaw": 0}, "duration": NaN}', "duration"),
        ('{"pose": {"x": 0, "y": 0, "z": 150, "roll": 0, "pitch": 0, "yaw": 0}, "duration": -1}', "duration"),
        ('{"pose": {"x": 0, "y": 0, "z": 150, "roll": 0, "pitch": 0, "yaw": 0}, "duraton": 2}', "duraton"),
        ("{}", "pose"),
    ],
)
async def test_invalid_goal_body_is_422_naming_the_field(daemon: Daemon, body: str, field: str) -> None:
    # Enabled, so a refusal can only come from validation, not from the mode check.
    await enable(daemon.client)
    r = await daemon.client.post("/v1/goal", content=body, headers={"Content-Type": "application/json"})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert detail["error"] == "invalid_request" and field in detail["message"], detail
    assert any(e["loc"][-1] == field for e in detail["errors"]), detail
    assert (await daemon.client.get("/v1/state")).json()["goal"] is None


async def test_commands_return_the_new_mode(daemon: Daemon) -> None:
    r = await daemon.client.post("/v1/stop")
    assert r.status_code == 409
    assert r.json()["detail"]["error"] == "not_enabled"
    assert (await daemon.client.post("/v1/enable")).json() == {"mode": "enabled"}
    start = await home(daemon.client)
    r = await daemon.client.post("/v1/goal", json={"pose": {**start, "x": start["x"] + 10.0}, "duration": 5.0})
    assert r.status_code == 202
    r = await daemon.client.post("/v1/stop")
    assert r.status_code == 200
    assert r.json()["mode"] in ("enabled", "moving")

    async def holding() -> bool:
        return (await daemon.client.get("/v1/state")).json()["mode"] == "enabled"

    await wait_for(holding, timeout=20.0, what="controlled stop ends in hold")
    state = (await daemon.client.get("/v1/state")).json()
    assert state["commanded"]["pose"]["x"] < start["x"] + 10.0 - POSITION_TOL_MM, "stop must not finish the goal"
    assert (await daemon.client.post("/v1/disable")).json() == {"mode": "disabled"}
    assert (await daemon.client.post("/v1/disable")).json() == {"mode": "disabled"}
    assert (await daemon.client.post("/v1/reset")).json() == {"mode": "disabled"}
