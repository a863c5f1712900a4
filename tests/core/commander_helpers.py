"""What the commander's tests share: a commander holding home, poses near it, a hand-built jump (`_Jump`), and
`Ticks`, which drives a commander as the core does and checks every command against the commander's guarantees."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from hypothesis import HealthCheck, Phase, settings

from kinematics import Geometry, Pose, inverse
from protocol import ANGLE_RESOLUTION_DEG, Setpoint
from service.core.commander import Advance, Command, Commander
from service.trajectory import MotionLimits, Trajectory, TrajectorySample, Twist, plan

PERIOD = 0.002  # s, the default 500 Hz
WIRE_STEP = math.radians(ANGLE_RESOLUTION_DEG)
LIMITS = MotionLimits()
# IK of the commanded pose must give the commanded angles to about this (FK and Newton both converge to 1e-12).
FK_TOLERANCE = 1e-7
# Derandomized, so a failure is the same on every run; no shrinking: a failing case is hundreds of ticks long and
# shrinking it would take minutes.
PROPERTY = settings(max_examples=100, deadline=None, derandomize=True, database=None,
                    phases=[Phase.explicit, Phase.generate], suppress_health_check=[HealthCheck.too_slow])

GEOMETRY = Geometry.default()
HOME = GEOMETRY.home


def _home_joints() -> tuple[np.ndarray, np.ndarray]:
    ik = inverse(GEOMETRY, HOME)
    return ik.drive_angles, ik.joints


def held(t: float = 0.0, limits: MotionLimits = LIMITS) -> Commander:
    """A commander holding home from MCU time `t`, as `enable` leaves it."""
    commander = Commander(GEOMETRY, limits, PERIOD)
    angles, joints = _home_joints()
    commander.hold(HOME, angles, joints, t)
    return commander


def near_home(dx: float = 0.0, dy: float = 0.0, dz: float = 0.0, roll: float = 0.0, pitch: float = 0.0,
              yaw: float = 0.0) -> Pose:
    """Home displaced by mm and degrees."""
    x, y, z = HOME.position.tolist()
    return Pose.from_xyzrpy(x + dx * 1e-3, y + dy * 1e-3, z + dz * 1e-3, math.radians(roll), math.radians(pitch),
                            math.radians(yaw))


def end_pose(trajectory: Trajectory | _Jump) -> Pose:
    return trajectory.sample(trajectory.duration + 1.0).pose


@dataclass(frozen=True)
class _Jump:
    """A hand-built trajectory the planner would never make: it asks for `goal` after `duration` (tiny), holding
    `start` until then. Only `sample` and `duration` are what the commander uses."""

    start: Pose
    goal: Pose
    duration: float = 1e-6

    def sample(self, t: float) -> TrajectorySample:
        if t >= self.duration:
            return TrajectorySample(self.goal, Twist.zero(), True)
        return TrajectorySample(self.start, Twist.zero(), False)


class Ticks:
    """Drives a commander tick by tick as the core does (`compute` for the next MCU time, then `advance`) and
    checks every SETPOINT against the commander's guarantees.

    Args:
        commander: an active commander.
    """

    def __init__(self, commander: Commander) -> None:
        self.commander = commander
        lo, hi = (float(v) for v in GEOMETRY.drive_limits)
        self.lo, self.hi = lo, hi
        self.wire: np.ndarray | None = None  # the last SETPOINT as the MCU decodes it
        self.outcomes: list[Advance] = []
        self.commands: list[Command] = []

    def tick(self) -> tuple[Command, Advance]:
        commander = self.commander
        step = commander.limits.drive_speed * commander.period
        previous = commander.angles.copy()
        cmd = commander.compute(commander.time + commander.delay + commander.period)
        assert cmd.sendable, f"no SETPOINT: {cmd.error}"
        angles = np.array(cmd.angles)
        assert np.all(angles >= self.lo) and np.all(angles <= self.hi), f"outside the drive limits: {angles}"
        assert np.all(np.abs(angles - previous) <= step * (1 + 1e-12)), (
            f"drive moved {math.degrees(float(np.max(np.abs(angles - previous)))):.4f}° in a tick, "
            f"clamp {math.degrees(step):.4f}°")
        wire = np.array(Setpoint.unpack(Setpoint(tuple(cmd.angles.tolist())).pack()).angles)
        if self.wire is not None:
            assert np.all(np.abs(wire - self.wire) <= step + WIRE_STEP + 1e-12)
        self.wire = wire
        outcome = commander.advance(cmd)
        if outcome in (Advance.ARRIVED, Advance.STOPPED):
            assert cmd.trajectory is not None and not cmd.clamped
            assert cmd.pose == end_pose(cmd.trajectory), "arrived away from the trajectory's end pose"
        if cmd.clamped:
            assert outcome not in (Advance.ARRIVED, Advance.STOPPED)
        self.outcomes.append(outcome)
        self.commands.append(cmd)
        return cmd, outcome

    def check_pose_is_fk(self, cmd: Command) -> None:
        """The pose the daemon reports is the one the drives were told: IK of it gives the commanded angles."""
        back = inverse(GEOMETRY, cmd.pose, seed=cmd.joints).drive_angles
        assert np.max(np.abs(back - cmd.angles)) <= FK_TOLERANCE, (
            f"commanded pose is {math.degrees(float(np.max(np.abs(back - cmd.angles)))):.4f}° of drive away "
            f"from the commanded angles (clamped={cmd.clamped})")

    def until_arrived(self, max_ticks: int, *, fk: bool = True) -> int:
        """Ticks until `Advance.ARRIVED` (or a stop's `STOPPED`) with nothing scheduled (0 if not moving); returns
        how many it took."""
        if not self.commander.moving:
            return 0
        for n in range(1, max_ticks + 1):
            cmd, outcome = self.tick()
            if fk:
                self.check_pose_is_fk(cmd)
            if outcome in (Advance.ARRIVED, Advance.STOPPED) and self.commander.scheduled is None:
                return n
        raise AssertionError(f"not arrived within {max_ticks} ticks")



def _moving() -> Commander:
    commander = held()
    commander.start(plan(GEOMETRY, HOME, near_home(4, 0, 2), LIMITS), 0.0)
    commander.advance(commander.compute(PERIOD))
    return commander


def _schedule(c: Commander) -> None:
    assert c.trajectory is not None
    switch_at = c.time + 3 * PERIOD
    sample = c.trajectory.sample(switch_at - c.t0)
    c.schedule(plan(GEOMETRY, sample.pose, near_home(-2, 1, 0), LIMITS, start_twist=sample.twist), switch_at)

