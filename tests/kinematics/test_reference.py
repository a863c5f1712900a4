"""Our conventions (frames, rotation order, θ2/θ3 meaning, crank branch) against independently computed values."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from kinematics import Geometry, Pose, UnreachablePose, inverse, inverse_batch


def test_reference_geometry_is_the_shipped_default(geometry: Geometry, reference: dict[str, Any]) -> None:
    assert Geometry.from_mapping(reference["geometry"]) == geometry


def test_closed_form_matches_reference(geometry: Geometry, reference: dict[str, Any]) -> None:
    assert len(reference["reachable"]) >= 20
    for case in reference["reachable"]:
        solution = inverse(geometry, Pose.from_xyzrpy(*case["pose_xyzrpy_m_rad"]))
        np.testing.assert_allclose(solution.joints, case["joints_rad"], atol=1e-12, rtol=0)
        np.testing.assert_array_equal(solution.drive_angles, solution.joints[:, 0])
        assert solution.iterations == 0


def test_warm_newton_matches_reference(geometry: Geometry, reference: dict[str, Any]) -> None:
    rng = np.random.default_rng(7)
    for case in reference["reachable"]:
        expected = np.array(case["joints_rad"])
        seed = expected + rng.uniform(-0.02, 0.02, size=expected.shape)
        solution = inverse(geometry, Pose.from_xyzrpy(*case["pose_xyzrpy_m_rad"]), seed=seed)
        assert solution.iterations > 0
        np.testing.assert_allclose(solution.joints, expected, atol=1e-12, rtol=0)


def test_batch_matches_reference(geometry: Geometry, reference: dict[str, Any]) -> None:
    cases = reference["reachable"] + reference["unreachable"]
    joints, reachable = inverse_batch(geometry, [case["pose_xyzrpy_m_rad"] for case in cases])
    count = len(reference["reachable"])
    assert reachable.tolist() == [True] * count + [False] * len(reference["unreachable"])
    np.testing.assert_allclose(joints[:count], [case["joints_rad"] for case in reference["reachable"]],
                               atol=1e-12, rtol=0)


@pytest.mark.parametrize("index", range(4))
def test_unreachable_reference_poses_raise(geometry: Geometry, reference: dict[str, Any], index: int) -> None:
    case = reference["unreachable"][index]
    with pytest.raises(UnreachablePose) as caught:
        inverse(geometry, Pose.from_xyzrpy(*case["pose_xyzrpy_m_rad"]))
    error = caught.value
    assert error.arms and len(error.arms) == len(error.reasons)
    for arm, reason in zip(error.arms, error.reasons, strict=True):
        assert reason.startswith(f"arm {arm}: ")
    if case["reachable_by_geometry"]:
        assert all("drive limit" in reason for reason in error.reasons)
        assert any(f"{case['max_abs_drive_deg']:.1f}°" in reason for reason in error.reasons)
    else:
        assert all("rod too" in reason for reason in error.reasons)
