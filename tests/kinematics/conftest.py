"""Fixtures and Hypothesis strategies for the kinematics tests."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import strategies as st

from kinematics import Geometry, Pose, UnreachablePose, inverse

DATA = Path(__file__).resolve().parent.parent / "data"

DEFAULT_MAPPING: dict[str, Any] = {
    "base_radius": 100.0,
    "base_height": 20.0,
    "crank_length": 30.0,
    "rod_length": 140.0,
    "platform_radius": 65.0,
    "drive_angles": [-15, 15, 105, 135, 225, 255],
    "crank_directions": [-105, 105, 15, 225, 135, 345],
    "platform_joint_angles": [-45, 45, 75, 165, 195, 285],
    "crank_branch": -1,
    "drive_limits": [-80.0, 80.0],
}


@pytest.fixture(scope="session")
def geometry() -> Geometry:
    return Geometry.default()


@pytest.fixture(scope="session")
def reference() -> dict[str, Any]:
    with (DATA / "kinematics_default.json").open() as stream:
        data: dict[str, Any] = json.load(stream)
    return data


def random_poses(rng: np.random.Generator, count: int, home_z: float = 0.153) -> np.ndarray:
    """Poses (count, 6) spread over the central workspace: ±15 mm, ±10 mm in z, ±6° per angle."""
    centre = np.array([0.0, 0.0, home_z, 0.0, 0.0, 0.0])
    span = np.array([0.015, 0.015, 0.010, *np.radians([6.0, 6.0, 6.0])])
    return rng.uniform(centre - span, centre + span, size=(count, 6))


def rod_end(geometry: Geometry, joints: np.ndarray) -> np.ndarray:
    """The issue's equation for arm i's rod end, written out per arm with plain math (6, 3)."""
    ends = np.empty((6, 3))
    for i in range(6):
        t1, t2, t3 = joints[i]
        xi, phi = geometry.drive_angles[i], geometry.crank_directions[i]
        d = np.array([geometry.base_radius[i] * math.cos(xi), geometry.base_radius[i] * math.sin(xi),
                      geometry.base_height[i]])
        u = np.array([math.cos(phi), math.sin(phi), 0.0])
        v = np.array([-math.sin(phi), math.cos(phi), 0.0])
        z = np.array([0.0, 0.0, 1.0])
        l1, l2 = geometry.crank_length[i], geometry.rod_length[i]
        ends[i] = (d + u * (l1 * math.cos(t1) + l2 * math.cos(t1 + t2) * math.cos(t3)) + v * l2 * math.sin(t3)
                   + z * (l1 * math.sin(t1) + l2 * math.sin(t1 + t2) * math.cos(t3)))
    return ends


def platform_joints_in_base(geometry: Geometry, pose: Pose) -> np.ndarray:
    """W_i = P + M p_i from the issue's definition of p_i (6, 3)."""
    zeta, r = geometry.platform_joint_angles, geometry.platform_radius
    p = np.column_stack((r * np.cos(zeta), r * np.sin(zeta), np.zeros(6)))
    return pose.position + p @ pose.rotation.T


@st.composite
def calibrated_mappings(draw: st.DrawFn, branch: int = -1) -> dict[str, Any]:
    """The default robot with every per-arm parameter perturbed, as a calibration would find it."""
    def per_arm(nominal: Any, spread: float) -> list[float]:
        base = np.broadcast_to(np.asarray(nominal, dtype=float), (6,))
        offsets = draw(st.lists(st.floats(-spread, spread), min_size=6, max_size=6))
        return [float(b + o) for b, o in zip(base, offsets, strict=True)]

    mapping = dict(DEFAULT_MAPPING)
    mapping.update(
        base_radius=per_arm(100.0, 2.0),
        base_height=per_arm(20.0, 1.0),
        crank_length=per_arm(30.0, 0.5),
        rod_length=per_arm(140.0, 2.0),
        platform_radius=per_arm(65.0, 1.5),
        drive_angles=per_arm(DEFAULT_MAPPING["drive_angles"], 1.0),
        crank_directions=per_arm(DEFAULT_MAPPING["crank_directions"], 1.0),
        platform_joint_angles=per_arm(DEFAULT_MAPPING["platform_joint_angles"], 1.0),
        crank_branch=branch,
        drive_limits=[-170.0, 170.0] if branch == 1 else [-80.0, 80.0],
    )
    return mapping


def pose_offsets() -> st.SearchStrategy[tuple[float, ...]]:
    """Offsets from home: ±12 mm in x, y, z and ±5° per angle."""
    mm = st.floats(-0.012, 0.012)
    deg = st.floats(-math.radians(5.0), math.radians(5.0))
    return st.tuples(mm, mm, mm, deg, deg, deg)


def offset_pose(home: Pose, offset: tuple[float, ...]) -> Pose:
    return Pose.from_xyzrpy(*(home.xyzrpy() + np.asarray(offset)))


def assert_batch_matches_single_poses(geometry: Geometry, poses: np.ndarray, joints: np.ndarray,
                                      reachable: np.ndarray) -> None:
    """`inverse_batch`'s answer, row by row, against `inverse` on each pose: same joints, same reachability."""
    for xyzrpy, row, ok in zip(poses, joints, reachable, strict=True):
        try:
            expected = inverse(geometry, Pose.from_xyzrpy(*xyzrpy)).joints
        except UnreachablePose:
            assert not ok
            continue
        assert ok
        np.testing.assert_allclose(row, expected, atol=1e-12, rtol=0)
