"""The one place where SI values become the external units: millimetres and degrees.

REST responses, Zenoh payloads and the CLI all come through here, so their field names and units cannot drift apart.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

from kinematics import Pose
from service.model import Event, LinkStats, LoopStats, PoseReading, StateSnapshot

if TYPE_CHECKING:
    from kinematics import FKSolution, Geometry, IKSolution

__all__ = [
    "event_dict",
    "forward_dict",
    "geometry_dict",
    "inverse_dict",
    "pose_dict",
    "pose_from_dict",
    "reading_dict",
    "state_dict",
]

_M_TO_MM = 1000.0
_S_TO_US = 1e6


def pose_dict(pose: Pose) -> dict[str, float]:
    """Pose as {x, y, z} in mm and {roll, pitch, yaw} in degrees."""
    x, y, z, roll, pitch, yaw = (float(v) for v in pose.xyzrpy())
    return {
        "x": x * _M_TO_MM,
        "y": y * _M_TO_MM,
        "z": z * _M_TO_MM,
        "roll": math.degrees(roll),
        "pitch": math.degrees(pitch),
        "yaw": math.degrees(yaw),
    }


def pose_from_dict(d: Mapping[str, float]) -> Pose:
    """Inverse of `pose_dict`: mm and degrees in, SI `Pose` out."""
    return Pose.from_xyzrpy(
        d["x"] / _M_TO_MM,
        d["y"] / _M_TO_MM,
        d["z"] / _M_TO_MM,
        math.radians(d["roll"]),
        math.radians(d["pitch"]),
        math.radians(d["yaw"]),
    )


def degrees(angles: Iterable[float]) -> list[float]:
    return [math.degrees(a) for a in angles]


def geometry_dict(geometry: Geometry) -> dict[str, Any]:
    """The geometry in mm/deg (`Geometry.to_mapping`) and its home pose (`pose_dict`) under ``home``."""
    return {**geometry.to_mapping(), "home": pose_dict(geometry.home)}


def inverse_dict(solution: IKSolution) -> dict[str, Any]:
    """An inverse-kinematics solution: the six drive angles and each arm's three joint angles, in degrees."""
    return {
        "drive_angles": degrees(solution.drive_angles),
        "joints": [degrees(arm) for arm in solution.joints],
        "iterations": int(solution.iterations),
    }


def forward_dict(solution: FKSolution) -> dict[str, Any]:
    """A forward-kinematics solution: the pose, the Newton steps taken, the residual in mm."""
    return {
        "pose": pose_dict(solution.pose),
        "iterations": int(solution.iterations),
        "residual_mm": float(solution.residual) * _M_TO_MM,
    }


def reading_dict(reading: PoseReading | None) -> dict[str, Any] | None:
    if reading is None:
        return None
    return {"pose": pose_dict(reading.pose), "drive_angles": degrees(reading.drive_angles)}


def _link_dict(link: LinkStats) -> dict[str, Any]:
    return {
        "connected": link.connected,
        "port": link.port,
        "frames_rx": link.frames_rx,
        "frames_tx": link.frames_tx,
        "crc_errors": link.crc_errors,
        "framing_errors": link.framing_errors,
        "dropped_bytes": link.dropped_bytes,
        "naks": link.naks,
        "reconnects": link.reconnects,
        "stale_frames": link.stale_frames,
    }


def _loop_dict(loop: LoopStats) -> dict[str, Any]:
    return {
        "target_rate_hz": loop.target_rate,
        "rate_hz": loop.rate,
        "ticks": loop.ticks,
        "overruns": loop.overruns,
        "jitter_p50_us": loop.jitter_p50 * _S_TO_US,
        "jitter_p99_us": loop.jitter_p99 * _S_TO_US,
        "jitter_max_us": loop.jitter_max * _S_TO_US,
        "compute_p50_us": loop.compute_p50 * _S_TO_US,
        "compute_p99_us": loop.compute_p99 * _S_TO_US,
        "compute_max_us": loop.compute_max * _S_TO_US,
        "missed": loop.missed,
        "latency_p50_us": loop.latency_p50 * _S_TO_US,
        "latency_p99_us": loop.latency_p99 * _S_TO_US,
        "latency_max_us": loop.latency_max * _S_TO_US,
        "host_stalls": loop.host_stalls,
    }


def state_dict(s: StateSnapshot, *, full: bool = True) -> dict[str, Any]:
    """A snapshot as JSON-ready data. `full=False` is the compact per-tick Zenoh sample."""
    out: dict[str, Any] = {
        "robot": s.robot,
        "stamp": s.stamp,
        # The MCU clock is what the commanded poses are sampled on: a subscriber differentiating them
        # needs it, host stamps carry the host's scheduling jitter.
        "mcu_time_us": s.mcu_time_us,
        "sequence": s.sequence,
        "mode": s.mode.value,
        "measured": reading_dict(s.measured),
        "commanded": reading_dict(s.commanded),
        "tracking_error": None if s.tracking_error is None else math.degrees(s.tracking_error),
    }
    if not full:
        return out
    out.update(
        link=_link_dict(s.link),
        loop=_loop_dict(s.loop),
        goal=None
        if s.goal is None
        else {
            "id": s.goal.id,
            "pose": pose_dict(s.goal.pose),
            "duration": s.goal.duration,
            "progress": s.goal.progress,
        },
        fk=None if s.fk is None else {"iterations": s.fk.iterations, "residual_mm": s.fk.residual * _M_TO_MM},
        fault=None if s.fault is None else {"code": s.fault.code, "message": s.fault.message},
    )
    return out


def event_dict(robot: str, event: Event) -> dict[str, Any]:
    data = {k: pose_dict(v) if isinstance(v, Pose) else v for k, v in event.data.items()}
    return {"robot": robot, "kind": event.kind.value, "stamp": event.stamp, **data}
