"""The daemon's parts built from its configuration: the controller, and what it is made of.

`load_parts` is also `hexapod check-config`'s: a configuration passes only if the geometry and the calibration it
names load too.
"""

from __future__ import annotations

import math

from kinematics import Geometry
from service.calibration import Calibration
from service.config import DaemonConfig
from service.controller import Controller, ControllerSettings
from service.trajectory import MotionLimits

__all__ = ["build_controller", "limits_from_config", "load_parts", "settings_from_config"]


def limits_from_config(cfg: DaemonConfig) -> MotionLimits:
    return MotionLimits.from_config(cfg.limits.model_dump())


def settings_from_config(cfg: DaemonConfig) -> ControllerSettings:
    return ControllerSettings(
        robot=cfg.robot,
        rate_hz=cfg.loop.rate_hz,
        watchdog_ms=cfg.loop.watchdog_ms,
        tracking_error=math.radians(cfg.loop.tracking_error_deg),
        tracking_error_time=cfg.loop.tracking_error_time_s,
        servo_time_constant=cfg.loop.servo_time_constant_ms / 1000.0,
        state_rate_hz=cfg.loop.state_rate_hz,
        idle_read=cfg.loop.idle_read_ms / 1000.0,
        event_loop=cfg.loop.event_loop,
        stale_periods=cfg.loop.stale_periods,
        stale_min=cfg.loop.stale_min_ms / 1000.0,
        handshake_timeout=cfg.link.handshake_timeout_s,
        reconnect_min=cfg.link.reconnect_min_s,
        reconnect_max=cfg.link.reconnect_max_s,
        baud=cfg.link.baud,
        codec=cfg.link.codec,
    )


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
