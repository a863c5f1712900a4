"""What the trajectory tests check against, independent of the code under test.

Speeds and accelerations come from finite differences of densely sampled poses (`Dense`), rotations through
scipy (`Rotation`), drive rates from `kinematics.inverse_batch` on the sampled poses.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from kinematics import Geometry, Pose, inverse_batch
from service.trajectory import MotionLimits, Trajectory

MM = 1e-3
DEG = math.pi / 180.0
LIMITS = MotionLimits()
# Second differences average the acceleration over two steps, so they never exceed its true bound; the
# slack is for rounding only. The blended orientation has a documented second-order excess.
SLACK = 1e-6
BLEND_ANGULAR_SLACK = 0.05


def near_home(geometry: Geometry, x: float = 0.0, y: float = 0.0, dz: float = 0.0,
              roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> Pose:
    """A pose given as an offset from home, millimetres and degrees."""
    hx, hy, hz, hr, hp, hw = geometry.home.xyzrpy().tolist()
    return Pose.from_xyzrpy(hx + x * MM, hy + y * MM, hz + dz * MM, hr + roll * DEG, hp + pitch * DEG,
                            hw + yaw * DEG)


class Dense:
    """A trajectory sampled every ``dt`` seconds, with finite-difference rates computed from the poses."""

    def __init__(self, trajectory: Trajectory, dt: float = 5e-4) -> None:
        count = max(math.ceil(trajectory.duration / dt), 1)
        self.times = np.linspace(0.0, trajectory.duration, count + 1)
        self.dt = float(self.times[1] - self.times[0]) if count else 0.0
        samples = [trajectory.sample(float(t)) for t in self.times]
        self.samples = samples
        self.positions = np.stack([s.pose.position for s in samples])
        self.rotations = np.stack([s.pose.rotation for s in samples])
        self.twist_linear = np.stack([s.twist.linear for s in samples])
        self.twist_angular = np.stack([s.twist.angular for s in samples])

    def linear_velocity(self) -> NDArray[np.float64]:
        v: NDArray[np.float64] = np.diff(self.positions, axis=0) / self.dt
        return v

    def angular_velocity(self) -> NDArray[np.float64]:
        # R[k+1] = Exp(ω·dt)·R[k] for base-frame ω.
        step = Rotation.from_matrix(self.rotations[1:] @ np.transpose(self.rotations[:-1], (0, 2, 1)))
        w: NDArray[np.float64] = step.as_rotvec() / self.dt
        return w

    def max_speed(self) -> tuple[float, float]:
        return (float(np.max(np.linalg.norm(self.linear_velocity(), axis=1))),
                float(np.max(np.linalg.norm(self.angular_velocity(), axis=1))))

    def max_accel(self) -> tuple[float, float]:
        lin = np.diff(self.linear_velocity(), axis=0) / self.dt
        ang = np.diff(self.angular_velocity(), axis=0) / self.dt
        # A move shorter than two steps has no second difference: nothing to bound (initial=0).
        return (float(np.max(np.linalg.norm(lin, axis=1), initial=0.0)),
                float(np.max(np.linalg.norm(ang, axis=1), initial=0.0)))

    def drive_rates(self, geometry: Geometry) -> NDArray[np.float64]:
        joints, reachable = inverse_batch(geometry, np.stack([s.pose.xyzrpy() for s in self.samples]))
        assert reachable.all()
        rates: NDArray[np.float64] = np.abs(np.diff(joints[:, :, 0], axis=0)) / self.dt
        return rates


def assert_within_limits(dense: Dense, limits: MotionLimits, angular_accel_slack: float = SLACK) -> None:
    lin_v, ang_v = dense.max_speed()
    lin_a, ang_a = dense.max_accel()
    assert lin_v <= limits.linear_speed * (1 + SLACK), f"linear speed {lin_v / MM:.3f} mm/s"
    assert ang_v <= limits.angular_speed * (1 + SLACK), f"angular speed {ang_v / DEG:.3f} deg/s"
    assert lin_a <= limits.linear_accel * (1 + SLACK), f"linear accel {lin_a / MM:.3f} mm/s²"
    assert ang_a <= limits.angular_accel * (1 + angular_accel_slack), f"angular accel {ang_a / DEG:.3f} deg/s²"



GOALS = {
    "long_x": dict(x=30.0),  # cruises at the linear speed limit
    "short_diagonal": dict(x=3.0, y=-2.0, dz=1.0),  # never reaches cruise: triangle
    "yaw": dict(yaw=8.0),
    "mixed": dict(x=-10.0, y=12.0, dz=2.0, roll=5.0, pitch=-6.0, yaw=7.0),
}
