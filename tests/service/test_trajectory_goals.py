"""Goals from outside: their numbers checked and refused naming the field, and relative moves composed."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kinematics import Geometry
from service.trajectory import InvalidGoal, Twist, compose_relative, plan, pose_from_xyzrpy
from tests.service.trajectory_oracles import LIMITS, near_home


@pytest.fixture(scope="module")
def geometry() -> Geometry:
    return Geometry.default()


def test_invalid_numbers_are_refused_naming_the_field(geometry: Geometry) -> None:
    home = near_home(geometry)
    with pytest.raises(InvalidGoal, match=r"goal\.pitch"):
        pose_from_xyzrpy([0.0, 0.0, 0.15, 0.0, math.nan, 0.0])
    with pytest.raises(InvalidGoal, match=r"goal\.x"):
        pose_from_xyzrpy([math.inf, 0.0, 0.15, 0.0, 0.0, 0.0])
    with pytest.raises(InvalidGoal, match="goal"):
        pose_from_xyzrpy([0.0, 0.0, 0.15])
    bad_twist = Twist(np.array([0.0, math.nan, 0.0]), np.zeros(3))
    with pytest.raises(InvalidGoal, match=r"start_twist\.linear\.y"):
        plan(geometry, home, home, LIMITS, start_twist=bad_twist)
    for duration in (0.0, -1.0, math.nan):
        with pytest.raises(InvalidGoal, match="duration"):
            plan(geometry, home, near_home(geometry, x=1.0), LIMITS, duration=duration)



def test_compose_relative_adds_translation_and_turns_about_base_axes(geometry: Geometry) -> None:
    current = near_home(geometry, x=5.0, roll=6.0, pitch=-3.0, yaw=20.0)
    delta = [0.002, -0.001, 0.003, 0.0, 0.0, math.radians(10.0)]
    result = compose_relative(current, delta)
    np.testing.assert_allclose(result.position, current.position + np.array(delta[:3]), atol=1e-15)
    # A yaw delta about the fixed base z axis: the yaw grows by 10°, roll and pitch unchanged.
    np.testing.assert_allclose(result.xyzrpy()[3:], current.xyzrpy()[3:] + np.array([0.0, 0.0, math.radians(10.0)]),
                               atol=1e-12)
    tilt = compose_relative(current, [0.0, 0.0, 0.0, math.radians(4.0), math.radians(-2.0), 0.0])
    expected = Rotation.from_euler("xyz", [4.0, -2.0, 0.0], degrees=True) * Rotation.from_matrix(current.rotation)
    np.testing.assert_allclose(tilt.rotation, expected.as_matrix(), atol=1e-12)
    assert compose_relative(current, np.zeros(6)) == current or np.allclose(
        compose_relative(current, np.zeros(6)).xyzrpy(), current.xyzrpy(), atol=1e-15)
    with pytest.raises(InvalidGoal, match=r"delta\.roll"):
        compose_relative(current, [0, 0, 0, math.nan, 0, 0])
