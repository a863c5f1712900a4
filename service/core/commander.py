"""The commander: command state → the next SETPOINT. Pure: no asyncio, no clock (MCU time is an argument).

It holds what the drives are told: the last commanded angles, joints, pose and twist, the trajectory in force and
one that is to take over from it at a switch time. `compute(t)` works out the SETPOINT for MCU time `t` without
changing anything, so it can be done ahead, between ticks; `advance(command)` makes a computed command the new
state once it is on the wire.

The last line of safety is here, under the planner's path check: whatever a trajectory says, a SETPOINT never
leaves the drive limits and never moves a drive further than `drive_speed × period` from the previous SETPOINT.
When that clamp bites, the commanded pose is the forward kinematics of the clamped angles, so the pose the daemon
reports is always the one the drives were told.

`version` counts every change that a sampled trajectory does not imply (hold, release, a new trajectory, a switch
taking over, a stop, an arrival, new limits). A command computed ahead, or a goal planned from a published basis,
is still valid exactly while the version is the one it was made at: one counter instead of identity checks.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from kinematics import ForwardKinematicsDiverged, Geometry, KinematicsError, Pose, forward, inverse
from protocol import Setpoint
from service.trajectory import MotionLimits, Trajectory, Twist, stop_trajectory

__all__ = ["SAME_TICK_S", "Advance", "Command", "CommandBasis", "Commander"]

# A command computed for MCU time t serves a STATE stamped within this of t (an MCU clock a microsecond or two off
# its nominal period); sampling the path that far off moves the command by nanometres.
SAME_TICK_S = 10e-6

FloatArray = np.ndarray


class Advance(enum.Enum):
    """What `Commander.advance` did besides moving the command on."""

    HOLDING = "holding"  # no trajectory: the same angles again
    MOVING = "moving"  # one step along the trajectory
    SWITCHED = "switched"  # the scheduled trajectory took over at its switch time
    ARRIVED = "arrived"  # the trajectory ended with this step; holding from now on
    FAILED = "failed"  # IK failed for the trajectory's pose: nothing was sent, the caller must fault


@dataclass(slots=True)
class Command:
    """One tick's SETPOINT and the command state it leads to, computed for MCU time `t` at `version`.

    Not frozen: one is built every tick, and a frozen dataclass's __init__ costs several times as much.
    """

    t: float
    version: int
    setpoint: Setpoint | None  # None when IK failed (`error`), or when not active
    angles: FloatArray  # (6,) rad, the clamped drive angles the SETPOINT carries
    joints: FloatArray  # (6, 3) rad
    pose: Pose
    twist: Twist
    trajectory: Trajectory | None  # in force at t (the scheduled one, if it takes over)
    t0: float
    took_over: bool
    done: bool
    clamped: bool
    error: KinematicsError | None = None
    prepared: object = None  # the caller's encoding of the SETPOINT, made ahead


class CommandBasis(NamedTuple):
    """What a goal is planned from: the command state at one version. A NamedTuple: one is published every tick."""

    version: int
    pose: Pose
    time: float
    trajectory: Trajectory | None
    t0: float
    scheduled: tuple[Trajectory, float] | None
    limits: MotionLimits


class Commander:
    """Command state → SETPOINTs, for one robot at one control period.

    Args:
        geometry: the robot (drive limits, IK and FK).
        limits: motion limits; `drive_speed` is the per-tick clamp.
        period: s, the control period (the MCU's STATE period).
    """

    def __init__(self, geometry: Geometry, limits: MotionLimits, period: float) -> None:
        self.geometry = geometry
        self.period = period
        self.version = 0
        self._lo, self._hi = (float(v) for v in geometry.drive_limits)
        self.limits = limits
        self._step = limits.drive_speed * period
        self._active = False
        self._angles: FloatArray = np.zeros(6)
        self._joints: FloatArray = np.zeros((6, 3))
        self._pose: Pose = geometry.home
        self._twist = Twist.zero()
        self._time = 0.0
        self._trajectory: Trajectory | None = None
        self._t0 = 0.0
        self._scheduled: tuple[Trajectory, float] | None = None
        self._held: Command | None = None  # the last holding command computed: see `compute`

    # ------------------------------------------------------------------ what it holds

    @property
    def active(self) -> bool:
        """True between `hold` and `release`: there is a command state to send."""
        return self._active

    @property
    def moving(self) -> bool:
        return self._trajectory is not None or self._scheduled is not None

    @property
    def angles(self) -> FloatArray:
        return self._angles

    @property
    def joints(self) -> FloatArray:
        return self._joints

    @property
    def pose(self) -> Pose:
        return self._pose

    @property
    def twist(self) -> Twist:
        return self._twist

    @property
    def time(self) -> float:
        """MCU time (s) of the last command that went out."""
        return self._time

    @property
    def trajectory(self) -> Trajectory | None:
        return self._trajectory

    @property
    def t0(self) -> float:
        return self._t0

    @property
    def scheduled(self) -> tuple[Trajectory, float] | None:
        return self._scheduled

    def basis(self) -> CommandBasis:
        return CommandBasis(self.version, self._pose, self._time, self._trajectory, self._t0, self._scheduled,
                            self.limits)

    def progress(self) -> float:
        """0..1 along the trajectory in force (1 when there is none)."""
        trajectory = self._trajectory
        if trajectory is None or trajectory.duration <= 0:
            return 1.0
        return min(1.0, max(0.0, (self._time - self._t0) / trajectory.duration))

    # ------------------------------------------------------------------ changes

    def hold(self, pose: Pose, angles: FloatArray, joints: FloatArray, t: float) -> None:
        """Start commanding: hold `angles` (the measured ones, so nothing jumps) from MCU time `t`."""
        self._active = True
        self._angles = np.array(angles, dtype=float)
        self._joints = np.array(joints, dtype=float)
        self._pose = pose
        self._twist = Twist.zero()
        self._time = t
        self._trajectory = None
        self._scheduled = None
        self.version += 1

    def release(self) -> None:
        """Stop commanding (drives off, a fault, the link lost): nothing to send until the next `hold`."""
        self._active = False
        self._trajectory = None
        self._scheduled = None
        self._twist = Twist.zero()
        self.version += 1

    def set_limits(self, limits: MotionLimits) -> None:
        """New motion limits (a reload): the clamp follows, and plans made under the old ones are stale."""
        self.limits = limits
        self._step = limits.drive_speed * self.period
        self.version += 1

    def start(self, trajectory: Trajectory, t0: float) -> None:
        """Follow `trajectory` from MCU time `t0` (from rest: it starts where the command holds)."""
        self._trajectory, self._t0 = trajectory, t0
        self._scheduled = None
        self.version += 1

    def schedule(self, trajectory: Trajectory, switch_at: float) -> None:
        """Let `trajectory` take over from the one in force at MCU time `switch_at` (it starts at that pose and
        velocity: the planner made it so)."""
        self._scheduled = (trajectory, switch_at)
        self.version += 1

    def stop(self) -> bool:
        """Decelerate along the current motion at the limits, then hold; False when not moving (nothing done)."""
        if not self._active or not self.moving:
            return False
        self._scheduled = None
        self._trajectory = stop_trajectory(self._pose, self._twist, self.limits)
        self._t0 = self._time
        self.version += 1
        return True

    # ------------------------------------------------------------------ the tick

    def is_current(self, command: Command | None, t: float) -> bool:
        """Whether `command`, computed earlier, is what `compute(t)` would give now."""
        return (command is not None and command.version == self.version
                and -SAME_TICK_S <= command.t - t <= SAME_TICK_S)

    def compute(self, t: float) -> Command:
        """The command for MCU time `t` from the current state, changing nothing. Not `active` (before `hold`, after
        `release`), there is nothing to send: the command carries no SETPOINT and holds the state as it is."""
        if not self._active:
            return Command(t, self.version, None, self._angles, self._joints, self._pose, self._twist, None, self._t0,
                           False, False, False)
        trajectory, t0, took_over = self._trajectory, self._t0, False
        scheduled = self._scheduled
        if scheduled is not None and t >= scheduled[1]:
            (trajectory, t0), took_over = scheduled, True
        pose, twist, joints, done = self._pose, self._twist, self._joints, False
        target = self._angles
        if trajectory is None:
            # Holding, every tick is the same SETPOINT until the version changes: work it out once (a memo, not
            # state: what it holds is what the clamps below would give again, for the angles it went out with).
            held = self._held
            if held is not None and held.version == self.version and held.angles is target:
                return Command(t, held.version, held.setpoint, target, joints, pose, twist, None, t0, False, False,
                               False)
        else:
            sample = trajectory.sample(t - t0)
            pose, twist = sample.pose, sample.twist
            done = sample.done and (took_over or scheduled is None)
            try:
                ik = inverse(self.geometry, pose, seed=self._joints)
            except KinematicsError as exc:
                return Command(t, self.version, None, self._angles, self._joints, pose, twist, trajectory, t0,
                               took_over, done, False, exc)
            target, joints = ik.drive_angles, ik.joints
        # np.clip spelled as its ufuncs: its Python wrapper cost ~7 µs a call.
        previous = self._angles
        clamped_target = np.minimum(np.maximum(target, previous - self._step), previous + self._step)
        clamped_target = np.minimum(np.maximum(clamped_target, self._lo), self._hi)
        clamped = trajectory is not None and not np.array_equal(clamped_target, target)
        if clamped:
            pose, joints = self._pose_of(clamped_target)
            done = False  # not there yet: the path's end is sampled again until the clamped drives reach it
        if trajectory is None and np.array_equal(clamped_target, target):
            clamped_target = target  # the same angles: the same array, so that the next tick finds its memo
        setpoint = Setpoint(tuple(clamped_target.tolist()))
        command = Command(t, self.version, setpoint, clamped_target, joints, pose, twist, trajectory, t0, took_over,
                          done, clamped)
        if trajectory is None:
            self._held = command
        return command

    def _pose_of(self, angles: FloatArray) -> tuple[Pose, FloatArray]:
        """The pose and joints the clamped `angles` give: FK seeded at the last commanded pose, the FK of angles one
        clamp step away (the pose the path wanted can be beyond FK's 20 mm / 10° assembly-mode window)."""
        try:
            pose = forward(self.geometry, angles, seed=self._pose).pose
            return pose, inverse(self.geometry, pose, seed=self._joints).joints
        except (ForwardKinematicsDiverged, KinematicsError):
            # The angles are within the drive limits and a step from the last ones, whose pose is known: say that.
            return self._pose, self._joints

    def advance(self, command: Command) -> Advance:
        """Make `command` (computed at the current version) the command state: it has gone out on the wire."""
        if command.error is not None:
            return Advance.FAILED
        outcome = Advance.HOLDING
        if command.took_over:
            self._trajectory, self._t0 = command.trajectory, command.t0
            self._scheduled = None
            self.version += 1
            outcome = Advance.SWITCHED
        if command.trajectory is not None:
            self._twist = command.twist
            self._pose = command.pose
            self._joints = command.joints
            if outcome is Advance.HOLDING:
                outcome = Advance.MOVING
            if command.done:
                self._trajectory = None
                self._twist = Twist.zero()
                self.version += 1
                outcome = Advance.ARRIVED
        self._angles = command.angles
        self._time = command.t
        return outcome
