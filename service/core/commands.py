"""The commands of the control core (enable, disable, stop, reset, a goal's install, new limits), with their
generation numbers. Part of `ControlCore` (a base class of it, kept apart so that each file holds one job): these
run on the core's event loop, like the tick.

Every command takes a new generation number. Enable, disable, reset, a fault and the link's coming and going also
change the *drive* generation; a confirmation (the MCU shows our ENABLE took, or our CLEAR_FAULT) or a timeout acts
only while the drive generation is the one its command made, so an older command's outcome never changes what a
newer one did: enable, disable and enable again within one MCU tick, and the first enable's timeout is void.
"""

from __future__ import annotations

import asyncio
import uuid
from dataclasses import dataclass

import numpy as np

from kinematics import Geometry, Pose, UnreachablePose, inverse
from protocol import ClearFault, Disable, Enable, HostSession, ProtocolError
from service.core.commander import Command, Commander
from service.core.listeners import Listeners
from service.core.modes import ModeMachine
from service.core.planning import PlanBasis, Planned, SwitchLead
from service.core.safety import SafetyMonitor, enable_refusal
from service.core.settings import ControllerSettings
from service.link import Link
from service.model import (
    ControllerError,
    EventKind,
    FaultInfo,
    FaultLatched,
    GoalAccepted,
    Mode,
    NotConnected,
    NotEnabled,
    PoseReading,
    Superseded,
)
from service.trajectory import MotionLimits

__all__ = ["Commands", "Superseded"]


@dataclass(slots=True)
class Waiter:
    generation: int
    future: asyncio.Future[None]
    seq: int = -1  # the ENABLE's frame seq: a STATE applying a SETPOINT sent after it confirms it


class Commands:
    """The command half of `ControlCore` (see `service.core.core` for the attributes it has there)."""

    url: str
    geometry: Geometry
    settings: ControllerSettings
    listeners: Listeners
    modes: ModeMachine
    commander: Commander
    safety: SafetyMonitor
    lead: SwitchLead
    link: Link | None
    session: HostSession | None
    loop: asyncio.AbstractEventLoop | None
    generation: int
    drive_generation: int
    fault: FaultInfo | None
    goal: tuple[str, Pose] | None
    measured: PoseReading | None
    mcu_time: float
    mcu_step: float
    basis: PlanBasis
    _prepared: Command | None
    _enable_wait: Waiter | None
    _reset_wait: Waiter | None
    _confirmed: bool
    _goal_timing: tuple[object, float, float] | None

    def write(self, data: bytes) -> None: ...
    def go(self, mode: Mode, reason: str) -> None: ...
    def drives_off(self) -> None: ...
    def finish_goal(self, how: str) -> None: ...
    def prepare_next(self) -> None: ...
    def command_now(self) -> None: ...
    def measurement(self) -> PoseReading | None: ...

    def new_generation(self, *, drives: bool) -> int:
        """A command's generation; `drives`: it changes the drive state, so older confirmations stop counting."""
        self.generation += 1
        if self.link is not None:
            self.link.resume()  # a command is not kept waiting behind a batch (`service.core.pacing`)
        if drives:
            self.drive_generation = self.generation
            for waiter in (self._enable_wait, self._reset_wait):
                if waiter is not None and not waiter.future.done():
                    waiter.future.set_exception(Superseded("a later command changed the drives first"))
        return self.generation

    def require_connected(self) -> HostSession:
        session = self.session
        if self.modes.mode is Mode.DISCONNECTED or session is None or self.link is None or not self.link.is_open:
            raise NotConnected(f"not connected to the MCU at {self.url}")
        return session

    def not_enabled_error(self) -> ControllerError:
        mode = self.modes.mode
        if mode is Mode.FAULT:
            return FaultLatched(self.fault_text())
        if mode is Mode.DISCONNECTED:
            return NotConnected(f"not connected to the MCU at {self.url}")
        return NotEnabled(f"drives are not enabled (mode {mode.value}); POST /v1/enable first")

    def fault_text(self) -> str:
        f = self.fault
        return f"fault latched: {f.code}: {f.message}; POST /v1/reset clears it" if f else "fault latched"

    async def enable(self) -> None:
        session = self.require_connected()
        if self.modes.mode is Mode.FAULT:
            raise FaultLatched(self.fault_text())
        if self.modes.enabled:
            return
        measured = self.measurement()
        if measured is None:
            raise NotConnected("no measurement from the MCU yet")
        refusal = enable_refusal(self.geometry, measured.drive_angles)
        if refusal is not None:
            raise ControllerError(refusal)
        try:
            joints = inverse(self.geometry, measured.pose).joints
        except UnreachablePose as exc:
            raise ControllerError(f"cannot enable at the measured pose: {exc}") from exc
        generation = self.new_generation(drives=True)
        angles = np.array(measured.drive_angles)
        # Commanded starts exactly where the robot is, so nothing jumps.
        self.commander.hold(measured.pose, angles, joints, self.mcu_time)
        self.safety.start(angles, self.mcu_time)
        self._confirmed = False
        self.goal = None
        self.write(session.send(Enable(), tag=generation))
        assert self.loop is not None and session.last_seq is not None
        waiter = self._enable_wait = Waiter(generation, self.loop.create_future(), session.last_seq)
        self.go(Mode.ENABLED, "enabled by request")
        try:
            await asyncio.wait_for(asyncio.shield(waiter.future), self.settings.handshake_timeout)
        except TimeoutError as exc:
            if self.drive_generation == generation and self.modes.enabled:
                self.drives_off()
                self.go(Mode.DISABLED, "MCU did not confirm ENABLE")
                raise ControllerError("the MCU did not confirm ENABLE in time") from exc
            raise Superseded("a later command changed the drives before the MCU confirmed ENABLE") from exc
        finally:
            if self._enable_wait is waiter:
                self._enable_wait = None

    async def disable(self) -> None:
        self.new_generation(drives=True)
        self.drives_off()
        if self.modes.enabled:
            self.finish_goal("disabled")
            self.go(Mode.DISABLED, "disabled by request")

    async def stop(self) -> None:
        if not self.modes.enabled:
            raise self.not_enabled_error()
        self.new_generation(drives=False)
        if self.commander.stop():
            self.finish_goal("stopped")
            self.prepare_next()

    async def reset(self) -> None:
        if self.modes.mode is not Mode.FAULT:
            return
        generation = self.new_generation(drives=True)
        session = self.session
        if session is None or self.link is None or not self.link.is_open:
            self.fault = None
            self.go(Mode.DISCONNECTED, "fault cleared; link down")
            return
        assert self.loop is not None
        try:
            disable = session.send(Disable(), tag=generation)
            clear = session.send(ClearFault(), tag=generation)
        except ProtocolError as exc:  # the MCU was reset: the session waits for the supervisor's new handshake
            raise NotConnected(f"the link to the MCU at {self.url} is starting over ({exc}); try again") from exc
        waiter = self._reset_wait = Waiter(generation, self.loop.create_future())
        self.write(disable)
        self.write(clear)
        try:
            # STATE frames already on their way still carry the old fault bits: wait for one that does not.
            await asyncio.wait_for(asyncio.shield(waiter.future), self.settings.handshake_timeout)
        except TimeoutError as exc:
            raise ControllerError("the MCU did not clear its fault; is the cause still there?") from exc
        finally:
            if self._reset_wait is waiter:
                self._reset_wait = None
        if self.drive_generation == generation and self.modes.mode is Mode.FAULT:
            self.fault = None
            self.go(Mode.DISABLED, "fault cleared by request")

    def install(self, planned: Planned, requested: float) -> GoalAccepted:
        """Make a plan made at the current version the current goal, or raise the refusal it is."""
        if planned.error is not None:
            raise planned.error
        trajectory, target = planned.trajectory, planned.target
        assert trajectory is not None
        self.new_generation(drives=False)
        goal_id = uuid.uuid4().hex[:12]
        if self.goal is not None:
            self.listeners.emit(EventKind.GOAL_REPLACED, id=self.goal[0], by=goal_id)
        self._goal_timing = (trajectory, requested, planned.seconds)
        from_rest = planned.switch_at is None
        if from_rest:
            # From rest the path starts a tick back, so that its first step answers the STATE already answered:
            # written now, it supersedes the hold at the MCU's next tick. The wire first: the events and the
            # mode change below take a few hundred microseconds.
            self.commander.start(trajectory, self.mcu_time - self.mcu_step)
            self._prepared = None
            self.command_now()
        else:
            assert planned.switch_at is not None
            self.commander.schedule(trajectory, planned.switch_at)
        self.goal = (goal_id, target)
        self.listeners.emit(EventKind.GOAL_ACCEPTED, id=goal_id, pose=target, duration=trajectory.duration)
        self.go(Mode.MOVING, f"goal {goal_id}")
        self.prepare_next()  # so that the next STATE is answered on the new path with a write alone
        self.basis = PlanBasis(self.modes.mode, target, self.commander.basis())
        return GoalAccepted(goal_id, trajectory.duration)

    def usable(self, planned: Planned) -> bool:
        """Whether `planned` may be installed now: made at the current version, its switch still ahead. Records
        its age either way (for the lead of the next switch)."""
        late = planned.switch_at is not None and self.commander.time >= planned.switch_at
        self.lead.record(self.commander.time - planned.basis_time, late)
        return self.modes.enabled and planned.version == self.commander.version and not late

    def set_limits(self, limits: MotionLimits) -> None:
        self.new_generation(drives=False)
        self.commander.set_limits(limits)
        self.basis = PlanBasis(self.modes.mode, self.basis.goal, self.commander.basis())
        self.prepare_next()
