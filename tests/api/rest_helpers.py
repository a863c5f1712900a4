"""What the end-to-end REST tests share: the tolerances a pose is held to, the home and measured poses read over
HTTP, and enabling the drives.
"""

from __future__ import annotations

from typing import Any

import httpx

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
