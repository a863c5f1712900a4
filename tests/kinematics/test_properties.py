"""Hypothesis properties on poses near home and on calibrated (per-arm perturbed) geometries, both branches."""

from __future__ import annotations

from typing import Any

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from kinematics import Geometry, Pose, UnreachablePose, forward, inverse, inverse_batch

from .conftest import (
    assert_batch_matches_single_poses,
    calibrated_mappings,
    offset_pose,
    platform_joints_in_base,
    pose_offsets,
    rod_end,
)

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
BRANCHES = st.sampled_from([-1, 1])


@st.composite
def robot_and_pose(draw: st.DrawFn) -> tuple[Geometry, Pose]:
    mapping: dict[str, Any] = draw(calibrated_mappings(branch=draw(BRANCHES)))
    geometry = Geometry.from_mapping(mapping)
    return geometry, offset_pose(geometry.home, draw(pose_offsets()))


def solve_or_skip(geometry: Geometry, pose: Pose) -> np.ndarray:
    try:
        joints: np.ndarray = inverse(geometry, pose).joints
    except UnreachablePose:
        assume(False)
        raise
    return joints


@SETTINGS
@given(robot_and_pose())
def test_closed_form_satisfies_the_model(case: tuple[Geometry, Pose]) -> None:
    geometry, pose = case
    joints = solve_or_skip(geometry, pose)
    np.testing.assert_allclose(rod_end(geometry, joints), platform_joints_in_base(geometry, pose), atol=1e-12, rtol=0)
    lo, hi = geometry.drive_limits
    assert np.all((joints[:, 0] >= lo) & (joints[:, 0] <= hi))


@SETTINGS
@given(robot_and_pose(), st.floats(-0.01, 0.01))
def test_warm_newton_agrees_with_closed_form(case: tuple[Geometry, Pose], nudge: float) -> None:
    geometry, pose = case
    joints = solve_or_skip(geometry, pose)
    warm = inverse(geometry, pose, seed=joints + nudge)
    np.testing.assert_allclose(warm.joints, joints, atol=1e-12, rtol=0)


@SETTINGS
@given(robot_and_pose())
def test_forward_of_inverse_is_identity(case: tuple[Geometry, Pose]) -> None:
    geometry, pose = case
    theta = solve_or_skip(geometry, pose)[:, 0]
    # Seeded from home, as the daemon does on start-up: up to 12 mm and 5° per axis away.
    solution = forward(geometry, theta, geometry.home)
    np.testing.assert_allclose(solution.pose.xyzrpy(), pose.xyzrpy(), atol=1e-10, rtol=0)


@SETTINGS
@given(robot_and_pose())
def test_inverse_of_forward_is_identity(case: tuple[Geometry, Pose]) -> None:
    # From drive angles: FK then IK returns the same drive angles, and the rods all have their length.
    geometry, pose = case
    theta = solve_or_skip(geometry, pose)[:, 0] + 0.002
    try:
        found = forward(geometry, theta, pose).pose
        back = inverse(geometry, found).drive_angles
    except UnreachablePose:
        assume(False)
        raise
    np.testing.assert_allclose(back, theta, atol=1e-10, rtol=0)


@SETTINGS
@given(robot_and_pose(), st.integers(0, 2**32 - 1))
def test_batch_agrees_with_single_poses(case: tuple[Geometry, Pose], seed: int) -> None:
    geometry, pose = case
    rng = np.random.default_rng(seed)
    poses = pose.xyzrpy() + rng.uniform(-1, 1, (8, 6)) * [0.01, 0.01, 0.01, 0.05, 0.05, 0.05]
    joints, reachable = inverse_batch(geometry, poses)
    assert_batch_matches_single_poses(geometry, poses, joints, reachable)


@SETTINGS
@given(calibrated_mappings(branch=-1))
def test_calibrated_home_has_level_cranks(mapping: dict[str, Any]) -> None:
    geometry = Geometry.from_mapping(mapping)
    np.testing.assert_allclose(inverse(geometry, geometry.home).drive_angles, np.zeros(6), atol=1e-10)
