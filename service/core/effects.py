"""What the deciders decide, as data: the control core carries each out (`ControlCore.apply`), in order.

Frozen and slotted: a decision is made, handed over and applied; nothing holds on to it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeAlias

import numpy as np

from kinematics import Pose
from protocol import Message
from service.core.safety import Fault
from service.model import ControllerError, Mode

__all__ = [
    "Await",
    "Effect",
    "EndGoal",
    "Enter",
    "Hold",
    "Latch",
    "Send",
    "Settle",
    "StopMotion",
    "Unlatch",
    "Warn",
]


@dataclass(frozen=True, slots=True)
class Send:
    """Send this message to the MCU, tagged with the drives' generation (a reset session cannot: then nothing)."""

    message: Message


@dataclass(frozen=True, slots=True)
class Hold:
    """Start commanding where the robot is: hold `angles` (rad, measured) at `pose`, with IK's `joints`."""

    pose: Pose
    angles: tuple[float, ...]
    joints: np.ndarray


@dataclass(frozen=True, slots=True)
class Enter:
    """Change mode along the table; leaving the enabled modes releases the drives and ends the goal in force."""

    mode: Mode
    reason: str


@dataclass(frozen=True, slots=True)
class Latch:
    """Latch `fault` and enter FAULT (drives off). `predates`: the MCU had it latched before this session."""

    fault: Fault
    predates: bool = False


@dataclass(frozen=True, slots=True)
class Unlatch:
    """The latched fault is cleared: FAULT → DISABLED (or, with the link down, it is forgotten)."""

    reason: str


@dataclass(frozen=True, slots=True)
class Await:
    """The command of `generation` waits for the MCU; `timeout` s later it is `CommandDecider.timed_out`."""

    generation: int
    timeout: float


@dataclass(frozen=True, slots=True)
class Settle:
    """The command of `generation` is over: done (`error` None) or refused with `error`."""

    generation: int
    error: ControllerError | None = None


@dataclass(frozen=True, slots=True)
class StopMotion:
    """Decelerate the motion in force at the limits, then hold."""


@dataclass(frozen=True, slots=True)
class EndGoal:
    """The goal in force ends now, with `result` (the mode stays: a stop's ramp is still moving)."""

    result: str


@dataclass(frozen=True, slots=True)
class Warn:
    """Nothing to do but say so in the journal."""

    message: str


Effect: TypeAlias = Send | Hold | Enter | Latch | Unlatch | Await | Settle | StopMotion | EndGoal | Warn
