"""Inverse kinematics: closed form against the model's equations, warm Newton against the closed form, both crank
branches, every unreachable cause, and the batch against single poses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kinematics import Geometry, KinematicsError, Pose, PoseError, UnreachablePose, inverse, inverse_batch

from .conftest import (
    DEFAULT_MAPPING,
    assert_batch_matches_single_poses,
    platform_joints_in_base,
    random_poses,
    rod_end,
)


def test_closed_form_puts_every_rod_end_on_its_platform_joint(geometry: Geometry) -> None:
    rng = np.random.default_rng(1)
    for xyzrpy in random_poses(rng, 200):
        pose = Pose.from_xyzrpy(*xyzrpy)
        solution = inverse(geometry, pose)
        assert solution.iterations == 0
        np.testing.assert_allclose(rod_end(geometry, solution.joints), platform_joints_in_base(geometry, pose),
                                   atol=1e-12, rtol=0)
        # The robot is assembled with its rods leaning the way they are built: cos θ3 > 0.
        assert np.all(np.cos(solution.joints[:, 2]) > 0.0)


def test_closed_form_picks_the_configured_crank_branch(geometry: Geometry) -> None:
    # Of the two crank angles that put the rod end on the joint, branch −1 is the one whose joint lies
    # counter-clockwise of the crank in the (u, z) plane: the rod then leans above the crank's line.
    pose = Pose.from_xyzrpy(0.004, -0.006, 0.158, 0.03, -0.02, 0.05)
    theta1 = inverse(geometry, pose).joints[:, 0]
    joints = platform_joints_in_base(geometry, pose) - geometry.drive_positions
    along_u = np.einsum("ij,ij->i", joints, geometry.crank_u)
    above = joints[:, 2] * np.cos(theta1) - along_u * np.sin(theta1)
    assert np.all(above > 0.0)


@pytest.mark.parametrize("branch", [-1, 1])
def test_both_branches_solve_the_same_equations_with_different_cranks(branch: int) -> None:
    mapping = dict(DEFAULT_MAPPING, crank_branch=branch, drive_limits=[-180.0, 180.0])
    geometry = Geometry.from_mapping(mapping)
    other = Geometry.from_mapping(dict(mapping, crank_branch=-branch))
    # home is the level-crank pose of the robot's own branch.
    np.testing.assert_allclose(inverse(geometry, geometry.home).drive_angles, np.zeros(6), atol=1e-12)
    assert math.copysign(1.0, geometry.home.position[2] - 0.02) == -branch
    rng = np.random.default_rng(2 + branch)
    home = geometry.home.xyzrpy()
    for offset in random_poses(rng, 50, home_z=0.0):
        pose = Pose.from_xyzrpy(*(home + offset))
        mine, theirs = inverse(geometry, pose), inverse(other, pose)
        assert np.all(np.abs(mine.drive_angles - theirs.drive_angles) > 0.1)
        target = platform_joints_in_base(geometry, pose)
        for solution in (mine, theirs):
            np.testing.assert_allclose(rod_end(geometry, solution.joints), target, atol=1e-12, rtol=0)
        seeded = inverse(geometry, pose, seed=mine.joints + 0.01)
        np.testing.assert_allclose(seeded.joints, mine.joints, atol=1e-12, rtol=0)


def test_mixed_branches_are_per_arm() -> None:
    branches = [-1, 1, -1, 1, -1, 1]
    mixed = Geometry.from_mapping(dict(DEFAULT_MAPPING, crank_branch=branches, drive_limits=[-180.0, 180.0]))
    low = Geometry.from_mapping(dict(DEFAULT_MAPPING, crank_branch=-1, drive_limits=[-180.0, 180.0]))
    high = Geometry.from_mapping(dict(DEFAULT_MAPPING, crank_branch=1, drive_limits=[-180.0, 180.0]))
    pose = Pose.from_xyzrpy(0.003, 0.002, 0.150, 0.02, 0.0, -0.03)
    expected = np.where(np.array(branches)[:, None] < 0, inverse(low, pose).joints, inverse(high, pose).joints)
    joints = inverse(mixed, pose).joints
    np.testing.assert_allclose(joints, expected, atol=1e-12, rtol=0)
    np.testing.assert_allclose(rod_end(mixed, joints), platform_joints_in_base(mixed, pose), atol=1e-12, rtol=0)


def test_warm_newton_agrees_with_closed_form_along_a_path(geometry: Geometry) -> None:
    # A 500 Hz path: each tick seeds Newton with the previous tick's joints, as the control loop does.
    times = np.arange(0.0, 2.0, 0.002)
    home = geometry.home.xyzrpy()
    amplitude = np.array([0.012, 0.010, 0.008, *np.radians([4.0, 3.0, 5.0])])
    path = home + amplitude * np.sin(2.0 * math.pi * np.outer(times, [0.5, 0.7, 0.9, 1.1, 0.6, 0.8]))
    seed = inverse(geometry, geometry.home).joints
    for xyzrpy in path:
        pose = Pose.from_xyzrpy(*xyzrpy)
        warm = inverse(geometry, pose, seed=seed)
        closed = inverse(geometry, pose)
        assert 1 <= warm.iterations <= 4
        np.testing.assert_allclose(warm.joints, closed.joints, atol=1e-12, rtol=0)
        seed = warm.joints


def test_newton_from_a_far_seed_falls_back_to_the_closed_form(geometry: Geometry) -> None:
    pose = Pose.from_xyzrpy(0.005, 0.0, 0.150, 0.0, 0.05, 0.0)
    closed = inverse(geometry, pose)
    # A seed on the other crank branch: Newton would converge there, which is not how the robot is built.
    other = Geometry.from_mapping(dict(DEFAULT_MAPPING, crank_branch=1, drive_limits=[-180.0, 180.0]))
    for seed in (inverse(other, pose).joints, closed.joints + 2.5, np.zeros((6, 3))):
        np.testing.assert_allclose(inverse(geometry, pose, seed=seed).joints, closed.joints, atol=1e-12, rtol=0)


def test_seed_must_be_six_by_three(geometry: Geometry) -> None:
    with pytest.raises(PoseError, match=r"\(6, 3\)"):
        inverse(geometry, geometry.home, seed=np.zeros(6))


def _only_arm(geometry: Geometry, arm: int, towards: float) -> Pose:
    """A pose that moves arm ``arm``'s joint radially outwards (towards > 0) by tilting about an axis
    through the platform centre perpendicular to it: the opposite arms barely move."""
    zeta = geometry.platform_joint_angles[arm]
    axis = np.array([-math.sin(zeta), math.cos(zeta), 0.0])
    from scipy.spatial.transform import Rotation

    rotation = Rotation.from_rotvec(-towards * axis).as_matrix()
    return Pose.from_rotation_matrix(geometry.home.position, rotation)


@pytest.mark.parametrize(
    ("pose", "words"),
    [
        (Pose.from_xyzrpy(0.0, 0.0, 0.200, 0.0, 0.0, 0.0), "rod too short"),
        (Pose.from_xyzrpy(0.0, 0.0, 0.080, 0.0, 0.0, 0.0), "rod too long"),
        (Pose.from_xyzrpy(0.0, 0.0, 0.120, 0.0, 0.0, 0.0), "drive limit"),
    ],
    ids=["too-short", "too-long", "drive-limit"],
)
def test_every_arm_at_fault_is_named_with_its_cause(geometry: Geometry, pose: Pose, words: str) -> None:
    with pytest.raises(UnreachablePose) as caught:
        inverse(geometry, pose)
    error = caught.value
    assert isinstance(error, KinematicsError) and isinstance(error, ValueError)
    assert error.arms == (0, 1, 2, 3, 4, 5)
    assert [reason.split(":")[0] for reason in error.reasons] == [f"arm {arm}" for arm in range(6)]
    assert all(words in reason for reason in error.reasons)
    # The batch agrees, and a seed does not talk Newton into a pose the closed form refuses.
    assert not inverse_batch(geometry, [pose.xyzrpy()])[1][0]
    with pytest.raises(UnreachablePose):
        inverse(geometry, pose, seed=inverse(geometry, geometry.home).joints)


def test_rod_too_short_is_computed_from_the_crank_tip_circle(geometry: Geometry) -> None:
    pose = Pose.from_xyzrpy(0.0, 0.0, 0.200, 0.0, 0.0, 0.0)
    with pytest.raises(UnreachablePose) as caught:
        inverse(geometry, pose)
    # Nearest distance from the joint to the circle the crank tip runs on, by sampling the circle.
    joint = platform_joints_in_base(geometry, pose)[0]
    angles = np.linspace(-math.pi, math.pi, 200_001)
    circle = (geometry.drive_positions[0] + 0.03 * np.outer(np.cos(angles), geometry.crank_u[0])
              + 0.03 * np.outer(np.sin(angles), [0.0, 0.0, 1.0]))
    nearest_mm = 1000.0 * float(np.min(np.linalg.norm(circle - joint, axis=1)))
    assert f"needs {nearest_mm:.1f} mm" in caught.value.reasons[0]


def test_drive_limit_names_only_the_arms_past_it() -> None:
    # Tighten arm 2's limit only by narrowing the global limit around the angles of a chosen pose.
    geometry = Geometry.default()
    pose = Pose.from_xyzrpy(0.010, -0.004, 0.150, 0.04, -0.03, 0.02)
    theta = inverse(geometry, pose).drive_angles
    order = np.argsort(theta)
    # Between the largest and second-largest angle: only the arm with the largest one is past the limit.
    limit = math.degrees(0.5 * (theta[order[-1]] + theta[order[-2]]))
    tight = Geometry.from_mapping(dict(DEFAULT_MAPPING, drive_limits=[-80.0, limit]))
    with pytest.raises(UnreachablePose) as caught:
        inverse(tight, pose)
    assert caught.value.arms == (int(order[-1]),)
    assert f"{math.degrees(theta[order[-1]]):.1f}° > {limit:.1f}°" in caught.value.reasons[0]


def test_one_arm_out_of_reach_is_the_only_one_named(geometry: Geometry) -> None:
    for arm in range(6):
        for tilt in np.radians(np.arange(5.0, 40.0, 0.5)):
            try:
                inverse(geometry, _only_arm(geometry, arm, float(tilt)))
            except UnreachablePose as exc:
                assert arm in exc.arms
                assert all(reason.startswith(f"arm {a}: ") for a, reason in zip(exc.arms, exc.reasons, strict=True))
                break
        else:
            pytest.fail(f"arm {arm} never became unreachable")


def test_batch_matches_single_poses_including_unreachable_rows(geometry: Geometry) -> None:
    rng = np.random.default_rng(3)
    poses = random_poses(rng, 300)
    poses[::7, 2] += 0.05  # some far too high
    poses[3::11, 2] -= 0.035  # some past the lower drive limit or out of reach
    joints, reachable = inverse_batch(geometry, poses)
    assert joints.shape == (300, 6, 3) and reachable.shape == (300,)
    assert 0 < reachable.sum() < 300
    assert_batch_matches_single_poses(geometry, poses, joints, reachable)


def test_batch_marks_arms_that_cannot_reach_with_nan(geometry: Geometry) -> None:
    joints, reachable = inverse_batch(geometry, [[0.0, 0.0, 0.200, 0.0, 0.0, 0.0], [0.0, 0.0, 0.120, 0.0, 0.0, 0.0]])
    assert reachable.tolist() == [False, False]
    assert np.all(np.isnan(joints[0]))
    # Past the drive limit only: the angles are kept, to show by how much.
    np.testing.assert_allclose(np.degrees(joints[1, :, 0]), -83.3, atol=0.05)


def test_batch_of_nothing(geometry: Geometry) -> None:
    joints, reachable = inverse_batch(geometry, np.empty((0, 6)))
    assert joints.shape == (0, 6, 3) and reachable.shape == (0,)


@pytest.mark.parametrize("bad", [np.zeros(6), np.zeros((3, 5)), [[0, 0, math.nan, 0, 0, 0]]])
def test_batch_rejects_bad_input(geometry: Geometry, bad: object) -> None:
    with pytest.raises(PoseError):
        inverse_batch(geometry, bad)
