"""Motion limits: from the configuration's units to SI and back, and what a configuration may not hold."""

from __future__ import annotations

import math

import pytest

from service.trajectory import InvalidLimits, MotionLimits, TrajectoryError
from tests.service.trajectory_oracles import LIMITS


def test_limits_from_config_converts_to_si() -> None:
    limits = MotionLimits.from_config({
        "linear_speed_mm_s": 50, "linear_accel_mm_s2": 250.0, "angular_speed_deg_s": 45,
        "angular_accel_deg_s2": 180, "drive_speed_deg_s": 120, "max_condition": 200,
    })
    assert limits.linear_speed == pytest.approx(0.050)
    assert limits.linear_accel == pytest.approx(0.250)
    assert limits.angular_speed == pytest.approx(math.pi / 4)
    assert limits.angular_accel == pytest.approx(math.pi)
    assert limits.drive_speed == pytest.approx(2 * math.pi / 3)
    assert limits.max_condition == 200


def test_limits_defaults_are_the_bench_robots() -> None:
    assert MotionLimits.from_config({}) == MotionLimits()
    assert MotionLimits().to_config() == pytest.approx({
        "linear_speed_mm_s": 100.0, "linear_accel_mm_s2": 500.0, "angular_speed_deg_s": 90.0,
        "angular_accel_deg_s2": 450.0, "drive_speed_deg_s": 300.0, "max_condition": LIMITS.max_condition,
    })


@pytest.mark.parametrize("value", [0, -5.0, math.nan, math.inf, "fast", True, None])
@pytest.mark.parametrize("key", ["linear_speed_mm_s", "angular_accel_deg_s2", "max_condition"])
def test_limits_from_config_refuses_bad_values_naming_the_key(key: str, value: object) -> None:
    with pytest.raises(InvalidLimits, match=key) as info:
        MotionLimits.from_config({key: value})
    assert info.value.key == key
    assert isinstance(info.value, TrajectoryError) and isinstance(info.value, ValueError)


def test_limits_from_config_refuses_unknown_key() -> None:
    with pytest.raises(InvalidLimits, match="linear_speed_m_s"):
        MotionLimits.from_config({"linear_speed_m_s": 0.1})
