"""The control core: one tick per STATE, and the commands, all on the core's event loop.

The MCU's timer paces everything: each STATE the session accepts is answered at once with the commander's SETPOINT
for that STATE's MCU time (worked out ahead, between ticks, so that answering is a write), and then checked:
calibration and the safety monitor, on the drive angles, every tick. The measured state — forward kinematics, the
snapshot, its listeners (the Zenoh sample, metrics) — is made at `state_rate_hz` (every n-th tick) and whenever
the mode changes: it is for people and programs watching, who do not need it at the loop's rate, and it was most of
a tick's cost. Whatever reads the measured pose (`measurement()`) gets the forward kinematics of the latest angles.
What the core decides about the wire it learns from `protocol.HostSession` events, never by poking at frames.

Every command (enable, disable, stop, reset, goal) takes a new generation number. Enable, disable, reset, a fault
and the link's coming and going also change the *drive* generation; a confirmation (the MCU shows our ENABLE took,
or our CLEAR_FAULT) or a timeout acts only while the drive generation is the one its command made, so an older
command's outcome never changes what a newer one did.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time

import numpy as np

from kinematics import ForwardKinematicsDiverged, Geometry, Pose, forward
from protocol import (
    Disable,
    Enable,
    FaultCode,
    HostSession,
    McuReset,
    NakReason,
    Prepared,
    ProtocolError,
    Refused,
    SessionEvent,
    State,
    StateReceived,
)
from service.calibration import Calibration
from service.core.commander import Advance, Command, Commander
from service.core.commands import Commands, Waiter
from service.core.listeners import Listeners
from service.core.liveness import Liveness
from service.core.modes import ModeMachine, is_enabled
from service.core.pacing import reads_in_batches
from service.core.planning import PlanBasis, SwitchLead
from service.core.safety import Fault, SafetyMonitor, SafetySettings, mcu_fault
from service.core.settings import ControllerSettings
from service.core.snapshots import build_snapshot
from service.link import Link, LinkError
from service.loopstats import LoopRecorder
from service.model import (
    ControllerError,
    EventKind,
    FaultInfo,
    FaultLatched,
    FKInfo,
    Mode,
    NotConnected,
    PoseReading,
    StateSnapshot,
)
from service.trajectory import MotionLimits

__all__ = ["ControlCore"]

log = logging.getLogger("service.controller")

# How a goal ends when the drives stop being enabled, by the mode they go to (`goal_finished`'s `result`).
_GOAL_END = {Mode.DISABLED: "disabled", Mode.FAULT: "fault", Mode.DISCONNECTED: "link lost"}

_SEQ_HALF = 1 << 15


def _seq_after(seq: int, ref: int) -> bool:
    """u16 serial-number order: `seq` was sent after `ref`."""
    return 0 < (seq - ref) % (1 << 16) < _SEQ_HALF


class ControlCore(Commands):
    """The mode machine, the commander, the safety monitor and the link's session, driven by STATE frames."""

    def __init__(self, url: str, *, geometry: Geometry, calibration: Calibration, limits: MotionLimits,
                 settings: ControllerSettings, listeners: Listeners) -> None:
        self.url = url
        self.robot = settings.robot
        self.geometry = geometry
        self.calibration = calibration
        self.settings = settings
        self.listeners = listeners
        self.period = 1.0 / settings.rate_hz
        self.modes = ModeMachine()
        self.commander = Commander(geometry, limits, self.period)
        self.safety = SafetyMonitor(SafetySettings(settings.tracking_error, settings.tracking_error_time,
                                                   settings.servo_time_constant))
        self.lead = SwitchLead(self.period)
        self.recorder = LoopRecorder(settings.rate_hz)
        self.liveness = Liveness(self)
        self.link: Link | None = None
        self.session: HostSession | None = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self.generation = 0
        self.drive_generation = 0
        self.fault: FaultInfo | None = None
        self.goal: tuple[str, Pose] | None = None
        self.measured: PoseReading | None = None
        self.fk: FKInfo | None = None
        self.measured_angles: tuple[float, ...] | None = None  # rad, calibrated, even when FK fails
        self._pose_stale = False  # measured_angles are newer than measured (FK is solved when it is asked for)
        self.state_every = settings.state_every
        self.batch_ticks = settings.batch_ticks
        self.batch_period = self.batch_ticks * self.period
        self._next_read = 0.0  # loop time of the next batch's read
        self._refresh_due = False
        self.mcu_time = 0.0  # s, the session's unwrapped timeline
        self.mcu_time_us: int | None = None
        self.mcu_step = self.period
        self.sequence = 0
        self.reconnects = 0
        self.last_state = 0.0  # monotonic, host
        self.last_goal_latency: tuple[float, float] | None = None
        # What the supervisor waits for during the handshake (a HELLO reply, the first STATE), if it does.
        self.supervisor_waiter: asyncio.Future[SessionEvent] | None = None
        self._measured_pose = geometry.home
        self._prepared: Command | None = None
        self._enable_wait: Waiter | None = None
        self._reset_wait: Waiter | None = None
        self._confirmed = False
        self._clearing_since: float | None = None  # MCU time a watchdog latch left from a lost link was cleared
        self._goal_timing: tuple[object, float, float] | None = None
        self.snapshot: StateSnapshot = build_snapshot(self)
        self.basis = PlanBasis(self.modes.mode, None, self.commander.basis())

    @property
    def limits(self) -> MotionLimits:
        return self.commander.limits

    # ------------------------------------------------------------------ the wire

    def write(self, data: bytes) -> None:
        link = self.link
        if link is None or not link.is_open:
            raise NotConnected(f"not connected to the MCU at {self.url}")
        link.write(data)

    def on_data(self, data: bytes, t_rx: float) -> None:
        session = self.session
        if session is None:
            return
        events = session.receive(data)
        # Read in a batch (`service.core.pacing`): each STATE is checked, only the newest is answered.
        batched = self._still()
        newest = -1
        if batched:
            for i, event in enumerate(events):
                if type(event) is StateReceived:
                    newest = i
        for i, event in enumerate(events):
            if type(event) is StateReceived:
                self._tick(event, t_rx, answer=not batched or i == newest, batched=batched)
            else:
                self._on_event(event)
        if self._refresh_due:
            self._refresh_due = False
            self.refresh()
        if self._still():
            self._pause_reading()

    def _still(self) -> bool:
        return self.batch_ticks > 1 and reads_in_batches(
            self.modes.mode, moving=self.commander.moving,
            awaiting=(self.supervisor_waiter is not None and not self.supervisor_waiter.done())
            or any(w is not None and not w.future.done() for w in (self._enable_wait, self._reset_wait)))

    def _pause_reading(self) -> None:
        link, loop = self.link, self.loop
        if link is None or loop is None:
            return
        # Phase-locked: one read every batch, whatever each read took (a batch that ends early only moves it on).
        now = loop.time()
        due = self._next_read + self.batch_period
        self._next_read = due if due > now else now + self.batch_period
        link.pause_until(self._next_read)

    def _on_event(self, event: SessionEvent) -> None:
        handshake = self.supervisor_waiter
        if handshake is not None and not handshake.done() and not isinstance(event, Refused | McuReset):
            handshake.set_result(event)
            return
        if isinstance(event, McuReset):
            self.enter_fault(Fault("mcu_reset", f"the MCU was reset ({event.reason})"))
            self.liveness.lost(LinkError("MCU reset"))
        elif isinstance(event, Refused):
            self._on_refused(event)
        else:
            log.warning("unexpected %s from the MCU", type(event).__name__)

    def _on_refused(self, event: Refused) -> None:
        nak, message = event.nak, event.message
        if event.tag is not None and event.tag != self.drive_generation:
            return  # refused under drive state a newer command has replaced (a SETPOINT that crossed a DISABLE)
        waiter = self._enable_wait
        if isinstance(message, Enable) and waiter is not None and not waiter.future.done():
            waiter.future.set_exception(FaultLatched("the MCU has a fault latched; POST /v1/reset")
                                        if nak.reason is NakReason.FAULT_LATCHED
                                        else ControllerError(f"the MCU refused ENABLE: {nak.reason.name}"))
            self.new_generation(drives=True)  # the hold SETPOINTs already sent will be refused too: not news
            self.drives_off()
            self.go(Mode.DISABLED, f"the MCU refused ENABLE: {nak.reason.name}")
            return
        what = type(message).__name__ if message is not None else f"type 0x{nak.refused_type:02x}"
        log.warning("MCU refused %s (seq %d): %s", what, nak.refused_seq, nak.reason.name)

    # ------------------------------------------------------------------ the tick

    def _tick(self, event: StateReceived, t_rx: float, *, answer: bool = True, batched: bool = False) -> None:
        # Compute is timed from here, not from t_rx: frames that arrived together share one t_rx, and the time a
        # frame waited behind the others is response latency, not its own compute.
        started = time.perf_counter()
        self.last_state = time.monotonic()
        state = event.state
        t = event.time_us * 1e-6
        step = event.step_us * 1e-6
        if 0 < step < 2 * self.period:
            self.mcu_step = step
        self.mcu_time, self.mcu_time_us = t, event.time_us
        if event.first:
            self.recorder.reset_link()
        waiter = self.supervisor_waiter
        if waiter is not None and not waiter.done():
            waiter.set_result(event)
        enabled = self.modes.enabled
        applied = self.commander.angles
        if enabled:
            self._confirm_enable(state)
            if answer:
                sent = self._command_tick(t)
                if sent is not None:
                    latency = sent - t_rx
                    self.recorder.response(latency)
                    self.listeners.latency_observed(latency)
        self.recorder.tick(t_rx, t, arrival=not batched)
        self._measure(state)
        self._check(state, t, applied, enabled)
        self.sequence += 1
        # The next SETPOINT before the snapshot and its listeners, whose work (the Zenoh sample above all) would leave
        # the commander's and the codec's code cold for it; neither depends on the other. The snapshot is made
        # after the chunk's last STATE (`on_data`), so a batch's is made from its newest.
        if answer:
            self.prepare_next()
        if self.sequence % self.state_every == 0:
            self._refresh_due = True
        self.basis = PlanBasis(self.modes.mode, None if self.goal is None else self.goal[1], self.commander.basis())
        self.recorder.computed(time.perf_counter() - started)

    def _confirm_enable(self, state: State) -> None:
        waiter = self._enable_wait
        if (waiter is not None and state.enabled and not waiter.future.done()
                and _seq_after(state.last_setpoint_seq, waiter.seq)):
            # The MCU applied a SETPOINT we sent after this ENABLE: the ENABLE took (a STATE that merely shows
            # the drives on may predate a DISABLE and this ENABLE, both still on the wire).
            self._confirmed = True
            waiter.future.set_result(None)

    def _check(self, state: State, t: float, applied: np.ndarray, enabled: bool) -> None:
        if self.modes.mode is Mode.FAULT:
            waiter = self._reset_wait
            if (waiter is not None and not waiter.future.done() and not state.watchdog_tripped
                    and state.fault is FaultCode.NONE):
                waiter.future.set_result(None)
            return
        if self._clearing_since is not None:
            if not state.watchdog_tripped and state.fault is FaultCode.NONE:
                self._clearing_since = None
            elif state.fault in (FaultCode.WATCHDOG, FaultCode.NONE) and t - self._clearing_since < 1.0:
                return  # the latch of our own absence, cleared at connect: STATEs in flight still show it
        if enabled and self.modes.enabled:
            fault = self.safety.check(t, applied=applied, measured=self.measured_angles, mcu_enabled=state.enabled,
                                      confirmed=self._confirmed, watchdog_tripped=state.watchdog_tripped,
                                      fault=state.fault)
        else:
            fault = mcu_fault(state.watchdog_tripped, state.fault)
        if fault is not None:
            self.enter_fault(fault)

    def prepare_next(self) -> None:
        """Work out the next tick's SETPOINT now, while the MCU is between ticks, so that the next STATE is answered
        with a write alone (the trajectory sample and IK are most of a tick's response time otherwise)."""
        session = self.session
        if self.modes.enabled and self.commander.active and session is not None:
            self._prepared = cmd = self.commander.compute(self.mcu_time + self.mcu_step)
            if cmd.setpoint is not None:
                cmd.prepared = session.prepare(cmd.setpoint, tag=self.drive_generation)

    def command_now(self) -> None:
        """Answer the last STATE again, with the command for its tick (a goal from rest leaves a tick earlier:
        the MCU applies the newest SETPOINT at its next tick)."""
        self._command_tick(self.mcu_time)

    def _command_tick(self, t: float) -> float | None:
        """Send the SETPOINT for MCU time `t` and move the command state on to it; returns the `perf_counter()`
        just after it was written, None if none was."""
        cmd, self._prepared = self._prepared, None
        if not self.commander.is_current(cmd, t):
            cmd = self.commander.compute(t)
        assert cmd is not None
        sent = None
        session = self.session
        if cmd.setpoint is not None and session is not None:
            try:
                self.write(session.commit(cmd.prepared) if isinstance(cmd.prepared, Prepared)
                           else session.send(cmd.setpoint, tag=self.drive_generation))
            except (LinkError, NotConnected, ProtocolError):
                return None
            sent = time.perf_counter()
        self._advance(cmd, sent)
        return sent

    def _advance(self, cmd: Command, sent: float | None) -> None:
        outcome = self.commander.advance(cmd)
        if outcome is Advance.FAILED:
            # The whole path was checked before it was accepted; reaching here means it was not enough.
            self.enter_fault(Fault("ik_failed", f"commanded pose became unreachable: {cmd.error}"))
            return
        if outcome is Advance.ARRIVED:
            self.finish_goal("arrived")
            self.go(Mode.ENABLED, "goal reached")
        timing = self._goal_timing
        if timing is not None and sent is not None and cmd.trajectory is timing[0]:
            self._goal_timing = None
            self.last_goal_latency = (sent - timing[1], timing[2])
            # The benchmark reads this line: goal latency is request → first SETPOINT of the new path; for a goal
            # that replaced a moving one, that SETPOINT comes at the switch planned ahead.
            log.info("goal: first SETPOINT %.2f ms after the request (planning %.2f ms%s)",
                     self.last_goal_latency[0] * 1e3, timing[2] * 1e3,
                     ", replacing a moving goal" if cmd.took_over else "")

    def _measure(self, state: State) -> None:
        # The drive angles are known whatever FK makes of them: the tracking check goes on without a pose.
        self.measured_angles = self.calibration.angles_from_reading(state.adc)
        self._pose_stale = True

    def measurement(self) -> PoseReading | None:
        """The measured pose and drive angles: the forward kinematics of the latest calibrated angles, solved here
        the first time they are asked for (None: no angles yet, or FK found no pose for them)."""
        if self._pose_stale:
            self._pose_stale = False
            self._solve_pose()
        return self.measured

    def _solve_pose(self) -> None:
        angles = self.measured_angles
        if angles is None:
            return
        try:
            fk = forward(self.geometry, angles, seed=self._measured_pose)
        except ForwardKinematicsDiverged:
            try:
                fk = forward(self.geometry, angles, seed=self.geometry.home)
            except ForwardKinematicsDiverged as exc:
                if self.measured is not None:  # once per lapse, not every tick
                    log.warning("forward kinematics failed for the measured drive angles: %s", exc)
                self.measured = self.fk = None
                return
        self._measured_pose = fk.pose
        self.measured = PoseReading(fk.pose, angles)
        self.fk = FKInfo(fk.iterations, fk.residual)

    def refresh(self) -> None:
        self.measurement()
        self.snapshot = snap = build_snapshot(self)
        self.listeners.publish(snap)

    # ------------------------------------------------------------------ modes

    def drives_off(self) -> None:
        session, link = self.session, self.link
        if session is not None and link is not None and link.is_open:
            # A reset session cannot send: the MCU that forgot us has its drives off already.
            with contextlib.suppress(LinkError, ProtocolError):
                link.write(session.send(Disable(), tag=self.drive_generation))
        self.commander.release()
        self.safety.stop()
        self._prepared = None

    def enter_fault(self, fault: Fault) -> None:
        if self.modes.mode in (Mode.FAULT, Mode.DISCONNECTED):
            return
        log.error("fault %s: %s", fault.code, fault.message)
        self.new_generation(drives=True)
        self.drives_off()
        self.finish_goal("fault")
        self.fault = FaultInfo(fault.code, fault.message, time.time())
        self.go(Mode.FAULT, fault.message)
        self.listeners.emit(EventKind.FAULT, code=fault.code, message=fault.message)

    def finish_goal(self, how: str) -> None:
        if self.goal is not None:
            goal_id, _ = self.goal
            self.goal = None
            self.listeners.emit(EventKind.GOAL_FINISHED, id=goal_id, result=how)

    def go(self, mode: Mode, reason: str) -> None:
        """Change mode (along the table: `modes.TRANSITIONS`). Leaving the enabled modes ends the goal in force,
        whichever way they are left: a disable, a fault, an unconfirmed or refused ENABLE, the link lost."""
        if self.goal is not None and self.modes.enabled and not is_enabled(mode) and self.modes.allows(mode):
            self.finish_goal(_GOAL_END.get(mode, mode.value))
        change = self.modes.go(mode, reason)
        if change is None:
            return
        if not self.modes.enabled and self.commander.active:
            self.commander.release()
            self.safety.stop()
            self._prepared = None
        log.info("mode %s -> %s (%s)", change.previous.value, mode.value, reason)
        self.listeners.emit(EventKind.MODE, mode=mode.value, previous=change.previous.value, reason=reason)
        self.basis = PlanBasis(self.modes.mode, None if self.goal is None else self.goal[1], self.commander.basis())
        self.refresh()

    def connected(self, firmware: str, clear_watchdog: bool) -> None:
        """The supervisor finished the handshake: drives off, whatever the MCU was doing before we came."""
        self.new_generation(drives=True)
        self._clearing_since = self.mcu_time if clear_watchdog else None
        self.fault = None
        self.go(Mode.DISABLED, f"connected to {self.url} (firmware {firmware})")

    def link_down(self, reason: str) -> None:
        self.new_generation(drives=True)
        self.liveness.cancel()
        if self.link is not None:
            self.link.close()
        self.link = None
        self.session = None
        self.measured = self.measured_angles = None
        self._pose_stale = False
        self.commander.release()
        self.safety.stop()
        self._prepared = None
        self.finish_goal("link lost")
        if self.modes.mode is not Mode.DISCONNECTED:
            self.go(Mode.DISCONNECTED, reason)
        else:
            self.refresh()
