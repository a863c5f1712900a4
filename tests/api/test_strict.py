"""Strict request schemas against a real uvicorn: JSON numbers only where numbers go, booleans only where booleans
go, every number within its physical bound; each refusal a 422 naming the field and the bound, and nothing moves.
Outputs read well: poses and durations rounded to 1e-6 of their unit."""

from __future__ import annotations

import json
from typing import Any

import pytest

from service.schemas import ANGLE_DEG, DURATION_S, POSITION_MM
from tests.api.conftest import Daemon
from tests.api.rest_helpers import enable, home

HEADERS = {"Content-Type": "application/json"}


def _goal(pose: dict[str, Any], **extra: Any) -> dict[str, Any]:
    return {"pose": pose, **extra}


async def _refused(daemon: Daemon, path: str, body: dict[str, Any] | str, field: str) -> dict[str, Any]:
    content = body if isinstance(body, str) else json.dumps(body)
    r = await daemon.client.post(path, content=content, headers=HEADERS)
    assert r.status_code == 422, r.text
    detail: dict[str, Any] = r.json()["detail"]
    assert detail["error"] == "invalid_request", detail
    assert any(e["loc"][-1] == field or e["loc"][-2:-1] == [field] for e in detail["errors"]), detail
    assert field in detail["message"], detail
    return detail


# Each: (where in the pose or the goal, the value), all of which pydantic's lax mode took before (issue 14).
COERCIONS = [
    ("x", "10"),
    ("x", True),
    ("yaw", False),
    ("z", "150"),
    ("duration", "2"),
    ("duration", True),
    ("relative", "yes"),
    ("relative", 1),
    ("relative", 0),
    ("relative", "true"),
    ("relative", None),
    ("x", [10]),
    ("x", {"value": 10}),
    ("x", None),
]


@pytest.mark.parametrize(("field", "value"), COERCIONS)
async def test_a_goal_with_a_mistyped_field_is_refused_and_nothing_moves(
    daemon: Daemon, field: str, value: Any
) -> None:
    await enable(daemon.client)
    start = await home(daemon.client)
    body = _goal({**start, field: value}) if field in start else _goal(start, **{field: value})
    await _refused(daemon, "/v1/goal", body, field)
    state = (await daemon.client.get("/v1/state")).json()
    assert state["goal"] is None and state["mode"] == "enabled"


@pytest.mark.parametrize("value", [False, True, "0", None, [0]])
async def test_drive_angles_must_be_numbers(daemon: Daemon, value: Any) -> None:
    angles: list[Any] = [0.0] * 6
    angles[3] = value
    detail = await _refused(daemon, "/v1/kinematics/forward", {"drive_angles": angles}, "drive_angles")
    assert any(e["loc"] == ["body", "drive_angles", 3] for e in detail["errors"]), detail
    everything_false = await _refused(daemon, "/v1/kinematics/forward", {"drive_angles": [False] * 6}, "drive_angles")
    assert len(everything_false["errors"]) == 6


async def test_integers_are_numbers(daemon: Daemon) -> None:
    start = await home(daemon.client)
    whole = {k: round(v) for k, v in start.items()}
    r = await daemon.client.post("/v1/kinematics/inverse", json={"pose": whole})
    assert r.status_code == 200, r.text
    r = await daemon.client.post("/v1/kinematics/forward", json={"drive_angles": [0, 0, 0, 0, 0, 0]})
    assert r.status_code == 200, r.text


@pytest.mark.parametrize(("field", "bound"), [
    ("x", POSITION_MM), ("y", POSITION_MM), ("z", POSITION_MM),
    ("roll", ANGLE_DEG), ("pitch", ANGLE_DEG), ("yaw", ANGLE_DEG),
])
@pytest.mark.parametrize("sign", [1.0, -1.0])
async def test_a_pose_beyond_its_physical_bound_is_refused_naming_field_and_bound(
    daemon: Daemon, field: str, bound: float, sign: float
) -> None:
    start = await home(daemon.client)
    for value in (sign * (bound + 0.001), sign * 1e300, sign * 1e308):
        for path, body in (
            ("/v1/kinematics/inverse", {"pose": {**start, field: value}}),
            ("/v1/goal", _goal({**start, field: value})),
            ("/v1/goal", _goal({**start, field: value}, relative=True)),
        ):
            detail = await _refused(daemon, path, body, field)
            assert f"{bound:g}" in detail["message"], detail
            assert len(detail["message"]) < 300, "the message must not echo a 300-digit number"
    # At the bound itself the schema takes it; the robot is what refuses (unreachable), still a 422.
    r = await daemon.client.post("/v1/kinematics/inverse", json={"pose": {**start, field: sign * bound}})
    assert r.status_code in (200, 422), r.text
    assert r.json().get("detail", {}).get("error", "unreachable") == "unreachable"


@pytest.mark.parametrize("duration", [0, -1, 1e-320 * -1, DURATION_S + 0.001, 1e20, 1e300, 1e308])
async def test_a_duration_outside_0_to_3600_s_is_refused_naming_the_bound(daemon: Daemon, duration: float) -> None:
    await enable(daemon.client)
    start = await home(daemon.client)
    detail = await _refused(daemon, "/v1/goal", _goal({**start, "x": start["x"] + 1.0}, duration=duration),
                            "duration")
    assert "3600" in detail["message"] or "greater than 0" in detail["message"], detail
    assert (await daemon.client.get("/v1/state")).json()["goal"] is None


async def test_drive_angles_beyond_a_turn_are_refused(daemon: Daemon) -> None:
    for value in (ANGLE_DEG + 1, -1e308):
        detail = await _refused(daemon, "/v1/kinematics/forward", {"drive_angles": [value] + [0.0] * 5},
                                "drive_angles")
        assert "360" in detail["message"], detail


async def test_a_relative_goal_at_the_bounds_is_a_refusal_not_a_500(daemon: Daemon) -> None:
    await enable(daemon.client)
    start = await home(daemon.client)
    r = await daemon.client.post("/v1/goal", json=_goal(
        {"x": POSITION_MM, "y": -POSITION_MM, "z": POSITION_MM, "roll": ANGLE_DEG, "pitch": -ANGLE_DEG,
         "yaw": ANGLE_DEG}, relative=True, duration=DURATION_S))
    assert r.status_code == 422, r.text
    assert r.json()["detail"]["error"] in ("unreachable", "drive_limit", "too_fast", "invalid_goal", "singular")
    r = await daemon.client.post("/v1/goal", json=_goal(start, duration=DURATION_S))
    assert r.status_code == 202, r.text


async def test_a_planned_duration_reads_rounded(daemon: Daemon) -> None:
    await enable(daemon.client)
    start = await home(daemon.client)
    for offset in (3.3, 7.1, 11.9):
        r = await daemon.client.post("/v1/goal", json=_goal({**start, "x": start["x"] + offset}))
        assert r.status_code == 202, r.text
        duration = r.json()["duration"]
        assert duration == round(duration, 6) and len(repr(duration)) <= 12, duration
    for offset, duration in ((2.0, 1.5), (4.0, 2.7)):
        r = await daemon.client.post("/v1/goal", json=_goal({**start, "x": start["x"] + offset}, duration=duration))
        assert r.json()["duration"] == duration, r.text


async def test_poses_in_answers_read_rounded(daemon: Daemon) -> None:
    state = (await daemon.client.get("/v1/state")).json()
    pose = (await daemon.client.get("/v1/pose")).json()["pose"]
    fk = (await daemon.client.post("/v1/kinematics/forward", json={"drive_angles": [1.3, 0, 0, 0, 0, 0]})).json()
    for reading in (state["measured"]["pose"], pose, fk["pose"], (await daemon.client.get("/v1/geometry")).json()
                    ["home"]):
        assert all(v == round(v, 6) for v in reading.values()), reading
