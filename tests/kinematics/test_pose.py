"""Pose conversions against scipy's Rotation (R = Rz(yaw)·Ry(pitch)·Rx(roll), quaternions scalar-last)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from kinematics import Pose, PoseError, rotation_from_rpy, rotations_from_rpy

angles = st.tuples(st.floats(-math.pi, math.pi), st.floats(-1.5, 1.5), st.floats(-math.pi, math.pi))
positions = st.tuples(*(st.floats(-1.0, 1.0),) * 3)


@given(angles)
def test_rotation_is_extrinsic_xyz(rpy: tuple[float, float, float]) -> None:
    expected = Rotation.from_euler("xyz", rpy).as_matrix()
    np.testing.assert_allclose(rotation_from_rpy(*rpy), expected, atol=1e-14)
    np.testing.assert_allclose(Pose.from_xyzrpy(0, 0, 0, *rpy).rotation, expected, atol=1e-14)
    # Extrinsic x-y-z is Rz · Ry · Rx composed left to right.
    composed = (Rotation.from_euler("z", rpy[2]) * Rotation.from_euler("y", rpy[1])
                * Rotation.from_euler("x", rpy[0])).as_matrix()
    np.testing.assert_allclose(rotation_from_rpy(*rpy), composed, atol=1e-14)


def test_stacked_rotations_are_extrinsic_xyz() -> None:
    rpy = np.random.default_rng(5).uniform(-math.pi, math.pi, (50, 3))
    np.testing.assert_allclose(rotations_from_rpy(rpy), Rotation.from_euler("xyz", rpy).as_matrix(), atol=1e-14)
    assert rotations_from_rpy(np.empty((0, 3))).shape == (0, 3, 3)


@given(positions, angles)
def test_quaternion_round_trip_against_scipy(position: tuple[float, ...], rpy: tuple[float, ...]) -> None:
    pose = Pose.from_xyzrpy(*position, *rpy)
    quat = pose.quaternion()
    expected = Rotation.from_euler("xyz", rpy).as_quat()
    expected = expected if expected[3] >= 0 else -expected
    np.testing.assert_allclose(quat, expected, atol=1e-12)
    again = Pose.from_quaternion(position, quat)
    np.testing.assert_allclose(again.rotation, pose.rotation, atol=1e-12)
    np.testing.assert_array_equal(again.position, pose.position)


rotvecs = st.tuples(*(st.floats(-2.0, 2.0),) * 3)


@given(positions, angles, positions, rotvecs)
def test_moved_is_the_translation_and_the_base_frame_rotation_vector_against_scipy(
        position: tuple[float, ...], rpy: tuple[float, ...], translation: tuple[float, float, float],
        rotvec: tuple[float, float, float]) -> None:
    pose = Pose.from_xyzrpy(*position, *rpy)
    moved = pose.moved(translation, rotvec)
    expected = Rotation.from_rotvec(rotvec).as_matrix() @ pose.rotation
    np.testing.assert_allclose(moved.rotation, expected, atol=1e-12)
    np.testing.assert_allclose(moved.position, np.add(position, translation), atol=1e-15)
    # Its roll, pitch, yaw are those of its own rotation (R = Rz·Ry·Rx): the pose is one, not two halves (away from
    # pitch ±90°, where roll and yaw are not determined and their read-back only nearly so).
    if abs(moved.rpy[1]) < 1.5:
        np.testing.assert_allclose(rotation_from_rpy(*moved.rpy), moved.rotation, atol=1e-9)
    assert not moved.rotation.flags.writeable and not moved.position.flags.writeable


def test_moved_by_nothing_is_the_same_pose() -> None:
    pose = Pose.from_xyzrpy(0.01, -0.02, 0.15, 0.1, -0.2, 0.3)
    still = pose.moved((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    np.testing.assert_array_equal(still.rotation, pose.rotation)
    np.testing.assert_array_equal(still.position, pose.position)
    np.testing.assert_allclose(still.rpy, pose.rpy, atol=1e-15)


@given(positions, angles)
def test_matrix_round_trip_against_scipy(position: tuple[float, ...], rpy: tuple[float, ...]) -> None:
    pose = Pose.from_xyzrpy(*position, *rpy)
    transform = pose.matrix()
    np.testing.assert_allclose(transform[:3, :3], Rotation.from_euler("xyz", rpy).as_matrix(), atol=1e-14)
    np.testing.assert_array_equal(transform[:3, 3], position)
    np.testing.assert_array_equal(transform[3], [0, 0, 0, 1])
    again = Pose.from_matrix(transform)
    # Angles may come back wrapped (yaw π as −π): compare what they mean.
    np.testing.assert_allclose(again.rotation, pose.rotation, atol=1e-12)
    np.testing.assert_array_equal(again.position, pose.position)


def test_xyzrpy_and_views(geometry: object) -> None:
    pose = Pose.from_xyzrpy(0.01, -0.02, 0.15, 0.1, -0.2, 0.3)
    np.testing.assert_array_equal(pose.xyzrpy(), [0.01, -0.02, 0.15, 0.1, -0.2, 0.3])
    assert pose.position.shape == (3,) and pose.rotation.shape == (3, 3)
    with pytest.raises(ValueError):
        pose.position[0] = 1.0
    assert pose == Pose(np.array([0.01, -0.02, 0.15]), np.array([0.1, -0.2, 0.3]))
    assert "x=10.000 mm" in repr(pose) and "yaw=17.189°" in repr(pose)


@pytest.mark.parametrize(
    ("build", "words"),
    [
        (lambda: Pose.from_xyzrpy(0, 0, math.nan, 0, 0, 0), "finite"),
        (lambda: Pose.from_xyzrpy(0, 0, "z", 0, 0, 0), "numbers"),
        (lambda: Pose.from_quaternion([0, 0, 0], [0, 0, 0, 2]), "unit norm"),
        (lambda: Pose.from_rotation_matrix([0, 0, 0], np.diag([1.0, 1.0, -1.0])), "proper rotation"),
        (lambda: Pose.from_rotation_matrix([0, 0], np.eye(3)), "shape"),
        (lambda: Pose.from_matrix(np.ones((4, 4))), "last row"),
    ],
    ids=["nan", "text", "quaternion-norm", "reflection", "position-shape", "transform-row"],
)
def test_bad_poses_are_refused(build: object, words: str) -> None:
    with pytest.raises(PoseError, match=words):
        build()  # type: ignore[operator]


def test_a_pickled_pose_comes_back_as_poses_are_built() -> None:
    """Poses cross to the REST API's process inside every snapshot: the same values, read-only, on one buffer."""
    import pickle

    from kinematics import Geometry, forward, inverse

    geometry = Geometry.default()
    built = Pose.from_xyzrpy(0.01, -0.02, 0.15, 0.1, -0.05, 0.2)
    measured = forward(geometry, inverse(geometry, built).drive_angles, seed=built).pose  # on the FK buffer
    for pose in (built, measured):
        back = pickle.loads(pickle.dumps(pose))
        assert back == pose and hash(back) == hash(pose)
        assert np.array_equal(back.rotation, pose.rotation)
        for array in (back.position, back.rpy, back.rotation):
            assert not array.flags.writeable
        # Views of one buffer, as `_fill` makes them (the inverse kinematics reads it whole).
        assert np.shares_memory(back._flat, back.rotation) and np.shares_memory(back._flat, back.position)
