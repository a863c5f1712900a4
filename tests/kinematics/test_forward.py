"""Forward kinematics: round trips over the workspace, residuals checked by the model's own equation, and the
divergence guard (iteration bound, another assembly mode)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kinematics import ForwardKinematicsDiverged, Geometry, KinematicsError, Pose, PoseError, forward, inverse

from .conftest import platform_joints_in_base, random_poses


def crank_tips_by_hand(geometry: Geometry, theta: np.ndarray) -> np.ndarray:
    """C_i = D_i + l1 (cos θ u_i + sin θ z), from the issue's rod-end equation with l2 = 0."""
    tips = np.empty((6, 3))
    for i in range(6):
        phi, xi = geometry.crank_directions[i], geometry.drive_angles[i]
        d = np.array([geometry.base_radius[i] * math.cos(xi), geometry.base_radius[i] * math.sin(xi),
                      geometry.base_height[i]])
        tips[i] = d + geometry.crank_length[i] * np.array(
            [math.cos(theta[i]) * math.cos(phi), math.cos(theta[i]) * math.sin(phi), math.sin(theta[i])])
    return tips


def rod_errors(geometry: Geometry, theta: np.ndarray, pose: Pose) -> np.ndarray:
    lengths = np.linalg.norm(platform_joints_in_base(geometry, pose) - crank_tips_by_hand(geometry, theta), axis=1)
    errors: np.ndarray = lengths - geometry.rod_length
    return errors


def pose_distance(a: Pose, b: Pose) -> tuple[float, float]:
    angle = (Rotation.from_matrix(a.rotation).inv() * Rotation.from_matrix(b.rotation)).magnitude()
    return float(np.linalg.norm(a.position - b.position)), float(angle)


def test_round_trip_over_the_workspace(geometry: Geometry) -> None:
    rng = np.random.default_rng(11)
    for xyzrpy in random_poses(rng, 200):
        pose = Pose.from_xyzrpy(*xyzrpy)
        theta = inverse(geometry, pose).drive_angles
        # Seeded a few millimetres and degrees off, like a last measured pose a few ticks old.
        seed = Pose.from_xyzrpy(*(xyzrpy + rng.uniform(-1, 1, 6) * [0.003, 0.003, 0.003, 0.03, 0.03, 0.03]))
        solution = forward(geometry, theta, seed)
        np.testing.assert_allclose(solution.pose.xyzrpy(), xyzrpy, atol=1e-10, rtol=0)
        assert solution.residual <= 1e-12
        assert np.abs(rod_errors(geometry, theta, solution.pose)).max() <= 1e-12


def test_reported_residual_is_the_rod_length_error(geometry: Geometry) -> None:
    theta = np.radians([5.0, -3.0, 8.0, 1.0, -6.0, 2.0])
    solution = forward(geometry, theta, geometry.home, tol=1e-4)
    assert solution.residual <= 1e-4
    assert solution.residual == pytest.approx(float(np.abs(rod_errors(geometry, theta, solution.pose)).max()),
                                              rel=1e-6, abs=1e-15)


def test_newton_converges_quadratically(geometry: Geometry) -> None:
    # A wrong Jacobian still converges, but linearly: a 2 mm seed error would take far more than 5 steps.
    pose = Pose.from_xyzrpy(0.006, -0.004, 0.155, 0.03, 0.02, -0.04)
    theta = inverse(geometry, pose).drive_angles
    seed = Pose.from_xyzrpy(*(pose.xyzrpy() + np.array([0.002, -0.002, 0.001, 0.01, -0.01, 0.01])))
    assert forward(geometry, theta, seed).iterations <= 5
    assert forward(geometry, theta, pose).iterations <= 1


def test_exact_seed_takes_no_step(geometry: Geometry) -> None:
    assert forward(geometry, np.zeros(6), geometry.home).iterations == 0


def test_iteration_bound(geometry: Geometry) -> None:
    theta = inverse(geometry, Pose.from_xyzrpy(0.01, 0.0, 0.150, 0.0, 0.05, 0.0)).drive_angles
    with pytest.raises(ForwardKinematicsDiverged, match="did not converge in 2 iterations") as caught:
        forward(geometry, theta, geometry.home, max_iterations=2)
    assert caught.value.iterations == 2
    assert caught.value.residual > 1e-9
    assert isinstance(caught.value, KinematicsError)


def test_a_seed_nowhere_near_any_assembly_diverges(geometry: Geometry) -> None:
    # Upside down: Newton wanders off and never satisfies the rods.
    with pytest.raises(ForwardKinematicsDiverged):
        forward(geometry, np.zeros(6), Pose.from_xyzrpy(0.0, 0.0, 0.153, 0.0, 0.0, math.pi))


def test_another_assembly_mode_is_refused(geometry: Geometry) -> None:
    # Seeded below the base, Newton finds the platform mirrored through the drives' plane: every rod length
    # is right, but it is not where the robot is.
    seed = Pose.from_xyzrpy(0.0, 0.0, -0.08, 0.0, 0.0, 0.0)
    with pytest.raises(ForwardKinematicsDiverged, match="another assembly mode") as caught:
        forward(geometry, np.zeros(6), seed)
    assert caught.value.residual <= 1e-12
    mirrored = forward(geometry, np.zeros(6), seed, max_distance=1.0, max_angle=math.pi).pose
    assert np.abs(rod_errors(geometry, np.zeros(6), mirrored)).max() <= 1e-12
    assert mirrored.position[2] == pytest.approx(2 * 0.020 - geometry.home.position[2], abs=1e-12)


def test_distance_and_angle_bounds_are_each_enforced(geometry: Geometry) -> None:
    target = Pose.from_xyzrpy(0.0, 0.0, geometry.home.position[2], 0.0, 0.0, math.radians(6.0))
    theta = inverse(geometry, target).drive_angles
    far = Pose.from_xyzrpy(0.012, 0.0, geometry.home.position[2], 0.0, 0.0, 0.0)
    distance, angle = pose_distance(far, target)
    forward(geometry, theta, far)  # 12 mm and 6° are within the defaults (20 mm, 10°)
    with pytest.raises(ForwardKinematicsDiverged, match="mm and"):
        forward(geometry, theta, far, max_distance=0.9 * distance)
    with pytest.raises(ForwardKinematicsDiverged, match="mm and"):
        forward(geometry, theta, far, max_angle=0.9 * angle)
    forward(geometry, theta, far, max_distance=1.1 * distance, max_angle=1.1 * angle)


@pytest.mark.parametrize("bad", [np.zeros(5), np.zeros((6, 1)), [0, 0, 0, math.inf, 0, 0]])
def test_bad_drive_angles(geometry: Geometry, bad: object) -> None:
    with pytest.raises(PoseError, match="6 finite"):
        forward(geometry, bad, geometry.home)
