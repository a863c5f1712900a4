"""The velocity Jacobian against finite differences of the inverse kinematics, and the conditioning measure
against numpy's condition number of that finite-difference Jacobian."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import kinematics._jacobian
from kinematics import (
    Geometry,
    Pose,
    PoseError,
    UnreachablePose,
    condition_number,
    condition_numbers,
    inverse,
    inverse_batch,
    inverse_batch_conditioned,
    inverse_displaced_conditioned,
    jacobian,
    well_conditioned,
)
from kinematics._jacobian import _normal_matrices

from .conftest import random_poses


def moved(pose: Pose, twist: np.ndarray, dt: float) -> Pose:
    """The pose after moving with twist [v, ω] (base frame, ω about the platform origin) for dt."""
    rotation = Rotation.from_rotvec(twist[3:] * dt).as_matrix() @ pose.rotation
    return Pose.from_rotation_matrix(pose.position + twist[:3] * dt, rotation)


def finite_difference_jacobian(geometry: Geometry, pose: Pose, h: float = 1e-6) -> np.ndarray:
    columns = []
    for k in range(6):
        twist = np.zeros(6)
        twist[k] = 1.0
        ahead = inverse(geometry, moved(pose, twist, h)).drive_angles
        behind = inverse(geometry, moved(pose, twist, -h)).drive_angles
        columns.append((ahead - behind) / (2.0 * h))
    return np.column_stack(columns)


def scaled_condition(geometry: Geometry, matrix: np.ndarray) -> float:
    scaled = matrix.copy()
    scaled[:, 3:] /= float(np.mean(geometry.platform_radius))
    return float(np.linalg.cond(scaled))


def test_jacobian_matches_finite_differences(geometry: Geometry) -> None:
    rng = np.random.default_rng(21)
    for xyzrpy in random_poses(rng, 40):
        pose = Pose.from_xyzrpy(*xyzrpy)
        analytic = jacobian(geometry, pose)
        numeric = finite_difference_jacobian(geometry, pose)
        np.testing.assert_allclose(analytic, numeric, rtol=1e-6, atol=1e-6 * np.abs(numeric).max())


def test_jacobian_predicts_drive_motion_along_a_twist(geometry: Geometry) -> None:
    pose = Pose.from_xyzrpy(0.006, -0.003, 0.150, 0.04, -0.02, 0.07)
    twist = np.array([0.02, -0.01, 0.03, 0.2, -0.3, 0.1])  # m/s, rad/s
    dt = 1e-5
    change = inverse(geometry, moved(pose, twist, dt)).drive_angles - inverse(geometry, pose).drive_angles
    np.testing.assert_allclose(jacobian(geometry, pose) @ twist * dt, change, rtol=1e-3, atol=1e-12)


def test_condition_number_against_numpy(geometry: Geometry) -> None:
    rng = np.random.default_rng(22)
    for xyzrpy in random_poses(rng, 20):
        pose = Pose.from_xyzrpy(*xyzrpy)
        expected = scaled_condition(geometry, finite_difference_jacobian(geometry, pose))
        assert condition_number(geometry, pose) == pytest.approx(expected, rel=1e-5)
    assert 1.0 <= condition_number(geometry, geometry.home) < 20.0


def test_condition_number_does_not_depend_on_units(geometry: Geometry) -> None:
    # The same robot in centimetres instead of millimetres: lengths scale, angles do not.
    mapping = geometry.to_mapping()
    for key in ("base_radius", "base_height", "crank_length", "rod_length", "platform_radius"):
        mapping[key] = [10.0 * v for v in mapping[key]]
    big = Geometry.from_mapping(mapping)
    pose = Pose.from_xyzrpy(0.005, 0.002, 0.155, 0.03, 0.01, -0.02)
    scaled = Pose.from_xyzrpy(0.05, 0.02, 1.55, 0.03, 0.01, -0.02)
    assert condition_number(big, scaled) == pytest.approx(condition_number(geometry, pose), rel=1e-9)


def test_condition_grows_towards_a_singularity(geometry: Geometry) -> None:
    # Turning the platform about z drags every joint sideways until three rods line up with their cranks
    # (rod too short beyond 40.2°): near there the drives lose their grip on the platform.
    yaws = np.radians(np.linspace(24.0, 40.0, 17))
    z = geometry.home.position[2]
    values = [condition_number(geometry, Pose.from_xyzrpy(0, 0, z, 0, 0, yaw)) for yaw in yaws]
    assert all(b > a for a, b in itertools.pairwise(values))
    assert values[-1] > 4.0 * values[0]
    with pytest.raises(UnreachablePose):
        inverse(geometry, Pose.from_xyzrpy(0, 0, z, 0, 0, math.radians(44.0)))


def test_batch_conditioning_matches_numpy_per_pose(geometry: Geometry) -> None:
    rng = np.random.default_rng(23)
    poses = random_poses(rng, 60)
    poses[::9, 2] = 0.20  # rod too short: no number
    poses[4] = [0.0, 0.0, 0.120, 0.0, 0.0, 0.0]  # past the drive limit, but every arm reaches: a number
    values = condition_numbers(geometry, poses)
    joints, _ = inverse_batch(geometry, poses)
    assert values.shape == (60,)
    np.testing.assert_array_equal(condition_numbers(geometry, poses, joints), values)
    for xyzrpy, value in zip(poses, values, strict=True):
        if xyzrpy[2] == 0.20:
            assert math.isnan(value)
            continue
        pose = Pose.from_xyzrpy(*xyzrpy)
        if xyzrpy[2] == 0.120:
            with pytest.raises(UnreachablePose):
                inverse(geometry, pose)
            assert value >= 1.0
            continue
        assert value == pytest.approx(scaled_condition(geometry, finite_difference_jacobian(geometry, pose)),
                                      rel=1e-5)


def test_batch_conditioning_rejects_bad_input(geometry: Geometry) -> None:
    with pytest.raises(PoseError, match=r"\(N, 6\)"):
        condition_numbers(geometry, np.zeros(6))
    with pytest.raises(PoseError, match="joints"):
        condition_numbers(geometry, np.zeros((2, 6)), np.zeros((3, 6, 3)))
    assert condition_numbers(geometry, np.empty((0, 6))).shape == (0,)


def test_jacobian_of_an_unreachable_pose(geometry: Geometry) -> None:
    with pytest.raises(UnreachablePose):
        jacobian(geometry, Pose.from_xyzrpy(0, 0, 0.2, 0, 0, 0))


def test_normal_matrices_are_the_scaled_jacobians_squared(geometry: Geometry) -> None:
    rng = np.random.default_rng(24)
    poses = random_poses(rng, 30)
    theta = inverse_batch(geometry, poses)[0][..., 0]
    normal = _normal_matrices(geometry, poses, theta)
    for xyzrpy, matrix in zip(poses, normal, strict=True):
        scaled = jacobian(geometry, Pose.from_xyzrpy(*xyzrpy))
        scaled[:, 3:] /= float(np.mean(geometry.platform_radius))
        np.testing.assert_allclose(matrix, scaled.T @ scaled, rtol=1e-12, atol=1e-12 * np.abs(matrix).max())
    theta[3, 2] = math.nan  # an arm that does not reach: no matrix
    assert np.isnan(_normal_matrices(geometry, poses, theta)[3]).all()


@pytest.mark.parametrize("bound", [1.05, 8.0, 12.0, 25.0, 100.0, 1e5])
def test_well_conditioned_agrees_with_the_numbers(geometry: Geometry, bound: float) -> None:
    # Bounds below, among and far above this sample's numbers (~5-20), and one too large for the Cholesky
    # shortcut: the answer must be the numbers' either way.
    rng = np.random.default_rng(25)
    poses = random_poses(rng, 80)
    poses[::11, 2] = 0.20  # rod too short
    joints, _ = inverse_batch(geometry, poses)
    expected = condition_numbers(geometry, poses, joints) <= bound
    np.testing.assert_array_equal(well_conditioned(geometry, poses, bound, joints), expected)
    np.testing.assert_array_equal(well_conditioned(geometry, poses, bound), expected)
    assert not well_conditioned(geometry, poses[::11], bound).any()


@pytest.fixture
def computed(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The sizes of the stacks whose condition numbers get computed exactly (eigenvalues), call by call."""
    sizes: list[int] = []
    exact = kinematics._jacobian._conditions

    def counting(matrices: np.ndarray) -> np.ndarray:
        sizes.append(len(matrices))
        return exact(matrices)

    monkeypatch.setattr(kinematics._jacobian, "_conditions", counting)
    return sizes


def test_the_cholesky_certificate_decides_alone_well_inside_the_bound(geometry: Geometry, computed: list[int]) -> None:
    poses = random_poses(np.random.default_rng(26), 40)
    numbers = condition_numbers(geometry, poses)
    largest = float(numbers.max())
    computed.clear()  # the reference numbers above were computed exactly, as they should be
    # trace ≤ 6·λmax: the certificate settles every pose whose number is below bound/√6, without eigenvalues.
    assert well_conditioned(geometry, poses, 3.0 * largest).all()
    assert inverse_batch_conditioned(geometry, poses, 3.0 * largest)[2].all()
    assert computed == []
    # Add one pose near a singularity (turned about z until rods line up with their cranks), past the bound: the
    # certificate fails for it, which alone gets its number computed, and only it is out.
    z = geometry.home.position[2]
    near = np.array([[0.0, 0.0, z, 0.0, 0.0, math.radians(40.0)]])
    assert condition_numbers(geometry, near)[0] > 3.0 * largest
    computed.clear()
    result = well_conditioned(geometry, np.vstack((poses, near)), 3.0 * largest)
    assert result.tolist() == [True] * len(poses) + [False]
    assert computed == [1]
    # A singular Jacobian (a rod perpendicular to its crank's path makes its row infinite) is never certified.
    theta = inverse_batch(geometry, poses)[0]
    theta[5, 2, 0] = math.nan  # the Jacobian of a pose whose angle is not finite is NaN: not certified, not within
    assert well_conditioned(geometry, poses, 3.0 * largest, theta).tolist() == [i != 5 for i in range(len(poses))]


def test_the_certificate_is_not_used_where_rounding_could_break_it(geometry: Geometry, computed: list[int]) -> None:
    poses = random_poses(np.random.default_rng(27), 10)
    assert well_conditioned(geometry, poses, 1e5).all()
    assert computed == [len(poses)]


def test_inverse_batch_conditioned_is_inverse_batch_and_well_conditioned(geometry: Geometry) -> None:
    rng = np.random.default_rng(28)
    poses = random_poses(rng, 60)
    poses[::9, 2] = 0.20  # rod too short: no arm angles
    poses[4::13, 5] = math.radians(40.0)  # some of these pass a drive limit but still reach
    joints, reachable = inverse_batch(geometry, poses)
    for bound in (8.0, 15.0, 100.0, 1e5):
        got_joints, got_reachable, got_conditioned = inverse_batch_conditioned(geometry, poses, bound)
        np.testing.assert_array_equal(got_joints, joints)
        np.testing.assert_array_equal(got_reachable, reachable)
        np.testing.assert_array_equal(got_conditioned, well_conditioned(geometry, poses, bound))
        np.testing.assert_array_equal(got_conditioned, condition_numbers(geometry, poses) <= bound)
    with pytest.raises(PoseError, match="finite"):
        inverse_batch_conditioned(geometry, [[0.0, 0.0, math.nan, 0.0, 0.0, 0.0]], 100.0)


def test_inverse_displaced_conditioned_is_inverse_batch_conditioned_of_the_moved_poses(geometry: Geometry) -> None:
    rng = np.random.default_rng(29)
    start = Pose.from_xyzrpy(0.004, -0.003, 0.152, math.radians(3.0), math.radians(-2.0), math.radians(5.0))
    translations = rng.uniform(-0.02, 0.02, (50, 3))
    rotvecs = rng.uniform(-0.3, 0.3, (50, 3))
    rotvecs[0] = 0.0  # no turn at all
    rotvecs[1] = [1e-13, -2e-13, 5e-14]  # below Rodrigues' small-angle cut-off
    translations[2], rotvecs[2] = 0.0, [0.0, 0.0, math.radians(50.0)]  # past the yaw singularity: rods too short
    translations[3] = [0.0, 0.0, 0.1]  # out of reach
    # The same poses built with scipy: R = Exp(v)·R0, P = P0 + t.
    rotations = Rotation.from_rotvec(rotvecs).as_matrix() @ start.rotation
    expected_poses = np.column_stack((start.position + translations,
                                      Rotation.from_matrix(rotations).as_euler("ZYX")[:, ::-1]))
    for bound in (12.0, 100.0):
        xyzrpy, joints, reachable, conditioned = inverse_displaced_conditioned(
            geometry, start, translations, rotvecs, bound)
        np.testing.assert_allclose(xyzrpy, expected_poses, atol=1e-13)
        expected = inverse_batch_conditioned(geometry, xyzrpy, bound)
        # The kernel solves from R as built, the other from R rebuilt from the angles: equal to rounding.
        np.testing.assert_allclose(joints, expected[0], rtol=0.0, atol=1e-12)
        np.testing.assert_array_equal(reachable, expected[1])
        np.testing.assert_array_equal(conditioned, expected[2])
        np.testing.assert_array_equal(conditioned, condition_numbers(geometry, xyzrpy) <= bound)
        assert not reachable[2] and not reachable[3] and reachable[:2].all()
    with pytest.raises(PoseError, match="rotvecs must have shape"):
        inverse_displaced_conditioned(geometry, start, translations, rotvecs[:, :2], 100.0)
    with pytest.raises(PoseError, match="translations must be finite"):
        inverse_displaced_conditioned(geometry, start, np.full((2, 3), math.nan), rotvecs[:2], 100.0)
    with pytest.raises(PoseError, match="differ in length"):
        inverse_displaced_conditioned(geometry, start, translations[:3], rotvecs[:2], 100.0)
