"""The REST API end to end: a real uvicorn server on 127.0.0.1, the real controller, the simulated STM32 on a pty.

Every request goes over a real TCP socket through httpx. Waits are bounded polls with generous deadlines; no
assertion is about how fast anything is.
"""

from __future__ import annotations

import re
import subprocess
import sys
from typing import Any

import httpx
import pytest

from service.api import schemas
from service.model import Mode
from service.views import state_dict
from tests.api.conftest import Daemon, wait_for

HOME_Z_RANGE_MM = (140.0, 170.0)  # the bench robot: home height ≈ 153 mm
POSITION_TOL_MM = 0.5
ANGLE_TOL_DEG = 0.1
AXES = ("x", "y", "z", "roll", "pitch", "yaw")


def pose_close(a: dict[str, float], b: dict[str, float]) -> bool:
    return all(abs(a[k] - b[k]) <= POSITION_TOL_MM for k in AXES[:3]) and all(
        abs(a[k] - b[k]) <= ANGLE_TOL_DEG for k in AXES[3:]
    )


async def home(client: httpx.AsyncClient) -> dict[str, float]:
    r = await client.get("/v1/geometry")
    assert r.status_code == 200
    pose: dict[str, float] = r.json()["home"]
    return pose


async def measured_pose(client: httpx.AsyncClient) -> dict[str, Any]:
    r = await client.get("/v1/pose")
    assert r.status_code == 200, r.text
    body: dict[str, Any] = r.json()
    return body


async def enable(client: httpx.AsyncClient) -> None:
    r = await client.post("/v1/enable")
    assert r.status_code == 200, r.text
    assert r.json()["mode"] in ("enabled", "moving")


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


async def test_the_token_guards_commands_and_reads_but_not_the_probes(daemon_with_token: Daemon) -> None:
    # tests/api/test_auth.py holds every route to the two scopes; this is the single `http.token` of before.
    client = daemon_with_token.client
    auth = {"Authorization": f"Bearer {daemon_with_token.token}"}
    assert (await client.get("/healthz")).status_code == 200
    assert (await client.get("/v1/state")).status_code == 401
    for path in ("/v1/enable", "/v1/disable", "/v1/stop", "/v1/reset"):
        r = await client.post(path)
        assert r.status_code == 401, path
        assert r.headers["www-authenticate"].startswith("Bearer")
        assert r.json()["detail"]["error"] == "unauthorized"
    r = await client.post("/v1/enable", headers={"Authorization": "Bearer wrong-token"})
    assert r.status_code == 401
    assert (await client.get("/v1/state", headers=auth)).json()["mode"] == "disabled", "a refused command does nothing"
    r = await client.post("/v1/enable", headers=auth)
    assert r.status_code == 200 and r.json()["mode"] == "enabled"
    pose = (await client.get("/v1/pose", headers=auth)).json()["pose"]
    assert (await client.post("/v1/kinematics/inverse", json={"pose": pose})).status_code == 401
    assert (await client.post("/v1/kinematics/inverse", json={"pose": pose}, headers=auth)).status_code == 200


async def test_unexpected_error_is_500_and_the_server_goes_on(
    daemon: Daemon, caplog: pytest.LogCaptureFixture
) -> None:
    async def broken() -> None:
        raise RuntimeError("deliberate failure for the test")

    daemon.app.add_api_route("/test/broken", broken, methods=["GET"])
    with caplog.at_level("ERROR", logger="service.api.errors"):
        r = await daemon.client.get("/test/broken")
    assert r.status_code == 500
    assert r.json()["detail"]["error"] == "internal"
    assert any(rec.exc_info and "deliberate failure" in str(rec.exc_info[1]) for rec in caplog.records)
    assert (await daemon.client.get("/healthz")).status_code == 200
    assert (await daemon.client.post("/v1/enable")).status_code == 200


UNIT = re.compile(r"\[(mm|deg|s|µs|Hz|count|fraction|index|sign)\]")


def numeric_properties(schema: dict[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
    """(model, field, property schema) for every number/integer field of every component model."""
    out = []

    def is_numeric(prop: dict[str, Any]) -> bool:
        stack = [prop]
        while stack:
            kind = stack.pop()
            if kind.get("type") in ("number", "integer"):
                return True
            stack.extend(kind.get("anyOf", []))
            if "items" in kind:
                stack.append(kind["items"])
        return False

    for name, model in schema["components"]["schemas"].items():
        if name in ("HTTPValidationError", "ValidationError"):
            continue  # FastAPI's own
        for field, prop in model.get("properties", {}).items():
            if is_numeric(prop):
                out.append((name, field, prop))
    return out


async def test_openapi_states_units_of_every_number(daemon: Daemon) -> None:
    r = await daemon.client.get("/openapi.json")
    assert r.status_code == 200
    schema = r.json()
    props = numeric_properties(schema)
    names = {(m, f) for m, f, _ in props}
    # The walk must actually see the fields we care about, or the check below proves nothing.
    assert {("PoseIn", "x"), ("GoalRequest", "duration"), ("LoopOut", "jitter_p99_us")} <= names
    missing = [(m, f) for m, f, p in props if not UNIT.search(p.get("description", ""))]
    assert not missing, f"numeric fields without a unit in their description: {missing}"
    assert (await daemon.client.get("/docs")).status_code == 200
    paths = schema["paths"]
    assert {"/v1/state", "/v1/goal", "/v1/pose", "/v1/kinematics/inverse", "/v1/kinematics/forward"} <= set(paths)
    assert "422" in paths["/v1/goal"]["post"]["responses"]


def test_unit_walk_flags_a_field_without_unit() -> None:
    # The unit check above must be able to fail: a schema with a bare number is reported.
    schema = {"components": {"schemas": {"M": {"properties": {"v": {"type": "number", "description": "speed"}}}}}}
    props = numeric_properties(schema)
    assert [(m, f) for m, f, p in props if not UNIT.search(p.get("description", ""))] == [("M", "v")]


def test_the_apis_modes_are_the_controllers_and_cost_no_numpy() -> None:
    # One Mode for the core and the API's bodies; service.model names Pose only for type checkers, so the REST
    # API's process can import it (and the schemas) without loading numpy.
    assert schemas.Mode is Mode
    probe = ("import sys, service.model, service.api.schemas; "
             "print(sorted(m for m in ('numpy', 'kinematics') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
