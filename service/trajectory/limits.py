"""The motion limits every planned path respects (`MotionLimits`) and the platform velocity (`Twist`), in SI.

Configuration gives the limits in mm/s, mm/s², deg/s, deg/s²; `MotionLimits.from_config` converts and checks
them, `MotionLimits.to_config` converts back. The defaults are the configuration's (`service.config_defaults`),
converted the same way.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from service.config_defaults import LIMITS
from service.trajectory.errors import InvalidLimits

__all__ = ["LIMIT_RANGES", "MotionLimits", "Twist"]

FloatArray = NDArray[np.float64]


_LIMIT_KEYS: dict[str, tuple[str, float]] = {
    # config key: (field, factor from config units to SI)
    "linear_speed_mm_s": ("linear_speed", 1e-3),
    "linear_accel_mm_s2": ("linear_accel", 1e-3),
    "angular_speed_deg_s": ("angular_speed", math.pi / 180.0),
    "angular_accel_deg_s2": ("angular_accel", math.pi / 180.0),
    "drive_speed_deg_s": ("drive_speed", math.pi / 180.0),
    "max_condition": ("max_condition", 1.0),
}
# The range each limit may take, in config units. Far beyond any robot of this kind either way, and what keeps the
# planner's arithmetic finite: a limit of 1e308 makes the path parameter's caps infinite (a trapezoid with no
# acceleration phase), one of 1e-300 a duration past what a float counts in seconds.
LIMIT_RANGES: dict[str, tuple[float, float]] = {
    "linear_speed_mm_s": (1e-3, 1e5),
    "linear_accel_mm_s2": (1e-3, 1e7),
    "angular_speed_deg_s": (1e-3, 1e5),
    "angular_accel_deg_s2": (1e-3, 1e7),
    "drive_speed_deg_s": (1e-3, 1e5),
    "max_condition": (1.0, 1e12),
}
_FIELD_KEYS = {fname: key for key, (fname, _) in _LIMIT_KEYS.items()}


def _si(key: str, value: float) -> float:
    """``value`` of config key ``key`` (mm/s, deg/s, …) in SI."""
    return float(value) * _LIMIT_KEYS[key][1]


def _default(key: str) -> float:
    """The limit's default: the configuration's (`service.config_defaults`), in SI."""
    value: float = getattr(LIMITS, key)
    return _si(key, value)


@dataclass(frozen=True, slots=True)
class MotionLimits:
    """Limits every planned path respects, in SI.

    Attributes
    ----------
    linear_speed : m/s, platform origin speed
    linear_accel : m/s²
    angular_speed : rad/s, platform angular speed (base frame)
    angular_accel : rad/s²
    drive_speed : rad/s, any drive angle's rate
    max_condition : bound on `kinematics.condition_number` along the path; poses beyond it count as singular

    Each within its `LIMIT_RANGES` (given there in config units): `InvalidLimits` otherwise, naming the key.
    """

    linear_speed: float = _default("linear_speed_mm_s")
    linear_accel: float = _default("linear_accel_mm_s2")
    angular_speed: float = _default("angular_speed_deg_s")
    angular_accel: float = _default("angular_accel_deg_s2")
    drive_speed: float = _default("drive_speed_deg_s")
    max_condition: float = _default("max_condition")  # service.config_defaults says why 100

    def __post_init__(self) -> None:
        for fname, key in _FIELD_KEYS.items():
            value = getattr(self, fname)
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise InvalidLimits(key, value, "must be a number")
            if not math.isfinite(value) or value <= 0.0:
                raise InvalidLimits(key, value, "must be positive and finite")
            _check_range(key, value / _LIMIT_KEYS[key][1])

    @classmethod
    def from_config(cls, mapping: Mapping[str, Any]) -> MotionLimits:
        """Build from a config table in mm/s, mm/s², deg/s, deg/s² (missing keys keep their defaults).

        Raises
        ------
        InvalidLimits
            naming the key, for an unknown key or a value that is not a number within its `LIMIT_RANGES`.
        """
        values: dict[str, float] = {}
        for key, raw in mapping.items():
            if key not in _LIMIT_KEYS:
                raise InvalidLimits(key, raw, f"unknown key (known: {', '.join(_LIMIT_KEYS)})")
            if not isinstance(raw, int | float) or isinstance(raw, bool):
                raise InvalidLimits(key, raw, "must be a number")
            _check_range(key, raw)
            values[_LIMIT_KEYS[key][0]] = _si(key, raw)
        return cls(**values)

    def to_config(self) -> dict[str, float]:
        """The inverse of `from_config`: config units (mm/s, deg/s, …)."""
        return {key: getattr(self, fname) / factor for key, (fname, factor) in _LIMIT_KEYS.items()}


def _check_range(key: str, value: float) -> None:
    """Refuse ``value`` (config units) outside the key's range, naming both."""
    low, high = LIMIT_RANGES[key]
    if math.isnan(value) or value <= 0.0:
        raise InvalidLimits(key, value, "must be positive and finite")
    # The relative slack lets a limit given at a bound in SI, through the unit factor's rounding, still pass.
    if not low * (1.0 - 1e-12) <= value <= high * (1.0 + 1e-12):
        raise InvalidLimits(key, value, f"must be within [{low:g}, {high:g}] (in the configuration's units)")


@dataclass(frozen=True, slots=True)
class Twist:
    """Platform velocity in the base frame: ``linear`` (3,) m/s of its origin, ``angular`` (3,) rad/s."""

    linear: FloatArray
    angular: FloatArray

    @classmethod
    def zero(cls) -> Twist:
        """At rest."""
        return cls(np.zeros(3), np.zeros(3))

    def is_zero(self) -> bool:
        """True when both parts are exactly zero."""
        return not (np.any(self.linear) or np.any(self.angular))
