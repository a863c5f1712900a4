"""The daemon's parts built from its configuration: the controller, and what it is made of.

`load_parts` is also `hexapod check-config`'s: a configuration passes only if the geometry and the calibration it
names load too.
"""

from __future__ import annotations

from kinematics import Geometry
from service.calibration import Calibration
from service.config import DaemonConfig
from service.controller import Controller, ControllerSettings
from service.trajectory import MotionLimits

__all__ = ["build_controller", "limits_from_config", "load_parts", "settings_from_config"]


def limits_from_config(cfg: DaemonConfig) -> MotionLimits:
    return MotionLimits.from_config(cfg.limits.model_dump())


def settings_from_config(cfg: DaemonConfig) -> ControllerSettings:
    return ControllerSettings.from_config(cfg.loop, cfg.link, robot=cfg.robot)


def load_parts(cfg: DaemonConfig) -> tuple[Geometry, Calibration, MotionLimits]:
    """Geometry, calibration and limits named by the configuration (built-in defaults when no file is named)."""
    geometry = Geometry.from_toml(cfg.geometry.file) if cfg.geometry.file else Geometry.default()
    calibration = Calibration.from_toml(cfg.calibration.file) if cfg.calibration.file else Calibration.default()
    return geometry, calibration, limits_from_config(cfg)


def build_controller(cfg: DaemonConfig, url: str) -> Controller:
    geometry, calibration, limits = load_parts(cfg)
    return Controller(
        url, geometry=geometry, calibration=calibration, limits=limits, settings=settings_from_config(cfg)
    )
