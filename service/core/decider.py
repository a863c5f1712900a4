"""The command decider: what enable, disable, stop and reset do to the drives, and what the MCU's answers to them
(a confirmation, a refusal) and their timeouts decide. Pure: no asyncio, no clock, no I/O; it returns effects,
which the control core applies in one place (`ControlCore.apply`, `service.core.effects`).

**The generation rule.** Every command and every change of the drives (a fault, the link's coming and going)
takes the next generation number; a change of the drives also becomes the *drives'* generation. A command that
waits for the MCU (an ENABLE's confirmation, a CLEAR_FAULT's) is *pending* under its generation, and a pending
command exists only while its generation is the drives' one: the change that makes it old settles it at once as
`Superseded`. So a confirmation, a refusal or a timeout acts only through the pending command of its own
generation (`_take`), and an older command's outcome never touches what a newer one did: enable, disable and
enable again within one MCU tick, and the first enable's timeout, NAK or confirmation changes nothing.

Frames carry the generation they were sent under as their session tag: the MCU's STATE says which SETPOINT it
applied (`StateReceived.applied`), so an ENABLE is confirmed by a STATE showing the drives on *and* applying a
SETPOINT of that ENABLE's generation, sent after it; a STATE that merely shows them on may predate a DISABLE
still on the wire.
"""

from __future__ import annotations

from typing import Literal

from kinematics import Geometry, UnreachablePose, inverse
from protocol import ClearFault, Disable, Enable, FaultCode, Message, NakReason, State
from service.core.effects import Await, Effect, EndGoal, Enter, Hold, Latch, Send, Settle, StopMotion, Unlatch, Warn
from service.core.modes import is_enabled
from service.core.safety import Fault, enable_refusal, mcu_fault
from service.model import (
    ControllerError,
    FaultInfo,
    FaultLatched,
    Mode,
    NotConnected,
    NotEnabled,
    PoseReading,
    Superseded,
)

__all__ = ["CommandDecider", "fault_text"]


Kind = Literal["enable", "reset"]


class CommandDecider:
    """The generations, the command waiting for the MCU (at most one: each takes the drives), and the rules.

    Args:
        url: the link, for messages.
        geometry: the robot (drive limits; IK of the pose enable holds).
        timeout: s, how long the MCU has to confirm an ENABLE or a CLEAR_FAULT.
    """

    def __init__(self, url: str, geometry: Geometry, timeout: float) -> None:
        self.url = url
        self.geometry = geometry
        self.timeout = timeout
        # Read by the core at every tick, so plain attributes (a property is a Python call each): the decider
        # alone writes them.
        self.generation = 0  # the newest command's or drive change's: work done ahead is valid while it lasts
        self.drives = 0  # the generation of the last change of the drives: what frames are tagged with
        self.pending: tuple[int, Kind] | None = None  # the command waiting for the MCU (a STATE may settle it)
        self.confirmed = False  # the MCU confirmed the ENABLE in force (before that, a disabled bit is expected)

    # ------------------------------------------------------------------ generations

    def command(self) -> int:
        """A command that leaves the drives as they are (a goal, a stop, new limits): its generation."""
        self.generation += 1
        return self.generation

    def drives_changed(self, why: str) -> list[Effect]:
        """The drives change (a drive command, a fault, the link): a new generation, and the pending command,
        now of an older one, is superseded."""
        self.generation += 1
        self.drives = self.generation
        pending, self.pending = self.pending, None
        if pending is None:
            return []
        what = "ENABLE" if pending[1] == "enable" else "CLEAR_FAULT"
        return [Settle(pending[0], Superseded(f"{why} before the MCU confirmed {what}"))]

    def _take(self, generation: object, kind: Kind) -> int | None:
        """The pending command of `kind`, if `generation` is its own: the one check every outcome goes through."""
        pending = self.pending
        if pending is None or pending != (generation, kind):
            return None
        self.pending = None
        return pending[0]

    # ------------------------------------------------------------------ commands

    def refusal(self, mode: Mode, fault: FaultInfo | None) -> ControllerError:
        """Why a command that needs enabled drives cannot run in `mode`."""
        if mode is Mode.FAULT:
            return FaultLatched(fault_text(fault))
        if mode is Mode.DISCONNECTED:
            return NotConnected(f"not connected to the MCU at {self.url}")
        return NotEnabled(f"drives are not enabled (mode {mode.value}); POST /v1/enable first")

    def enable(self, mode: Mode, connected: bool, measured: PoseReading | None, fault: FaultInfo | None
               ) -> list[Effect]:
        """Power the drives holding the measured pose. Raises the refusal (a `ControllerError`), changing nothing.

        Args:
            mode: the core's mode now.
            connected: the link is up and its session can send.
            measured: the measured pose and drive angles (None: none yet, or FK found no pose).
            fault: the latched fault, for the refusal's message.
        """
        if mode is Mode.DISCONNECTED or not connected:
            raise NotConnected(f"not connected to the MCU at {self.url}")
        if mode is Mode.FAULT:
            raise FaultLatched(fault_text(fault))
        if is_enabled(mode):
            return []
        if measured is None:
            raise NotConnected("no measurement from the MCU yet")
        why = enable_refusal(self.geometry, measured.drive_angles)
        if why is not None:
            raise ControllerError(why)
        try:
            joints = inverse(self.geometry, measured.pose).joints
        except UnreachablePose as exc:
            raise ControllerError(f"cannot enable at the measured pose: {exc}") from exc
        effects = self.drives_changed("a later command changed the drives")
        self.pending, self.confirmed = (self.generation, "enable"), False
        return [*effects, Hold(measured.pose, measured.drive_angles, joints), Send(Enable()),
                Enter(Mode.ENABLED, "enabled by request"), Await(self.generation, self.timeout)]

    def disable(self, mode: Mode) -> list[Effect]:
        """Drives off, in any mode (a DISABLE goes out even when they are off already: the MCU may think not)."""
        effects: list[Effect] = [*self.drives_changed("a later command changed the drives"), Send(Disable())]
        if is_enabled(mode):
            effects.append(Enter(Mode.DISABLED, "disabled by request"))
        return effects

    def stop(self, mode: Mode, fault: FaultInfo | None, moving: bool) -> list[Effect]:
        """A controlled stop of whatever moves, then hold. Raises the refusal when the drives are not enabled."""
        if not is_enabled(mode):
            raise self.refusal(mode, fault)
        self.command()
        if moving:
            return [StopMotion(), EndGoal("stopped")]
        if mode is Mode.MOVING:  # a goal in force with nothing left to move: it ends here
            return [EndGoal("stopped"), Enter(Mode.ENABLED, "stopped")]
        return []

    def reset(self, mode: Mode, connected: bool, fault: FaultInfo | None) -> list[Effect]:
        """Clear a latched fault: DISABLE and CLEAR_FAULT, and wait for a STATE without it. With the link down,
        the fault is forgotten (the MCU's own, if any, is reported again at connect)."""
        if mode is Mode.DISCONNECTED:
            return [] if fault is None else [*self.drives_changed("a reset"), Unlatch("fault cleared; link down")]
        if mode is not Mode.FAULT:
            return []
        if not connected:  # the MCU was reset: the session waits for the supervisor's new handshake
            raise NotConnected(f"the link to the MCU at {self.url} is starting over; try again")
        effects = self.drives_changed("a later command changed the drives")
        self.pending = (self.generation, "reset")
        return [*effects, Send(Disable()), Send(ClearFault()), Await(self.generation, self.timeout)]

    # ------------------------------------------------------------------ the MCU's answers

    def connected(self, fault: FaultInfo | None, state: State, firmware: str) -> list[Effect]:
        """The handshake is done and `state` is the first STATE: drives off whatever the MCU was doing; a fault
        latched before the link was lost stays latched, and one the MCU latched before the session is one."""
        effects = self.drives_changed("the link came up")
        if fault is not None:
            return [*effects, Enter(Mode.FAULT, f"fault {fault.code} still latched from before the link was lost "
                                                "(POST /v1/reset clears it)")]
        earlier = mcu_fault(state.watchdog_tripped, state.fault)
        if earlier is not None:
            return [*effects, Latch(Fault(earlier.code, f"{earlier.message}, latched before this session "
                                                        f"(connected to {self.url}, firmware {firmware})"),
                                    predates=True)]
        return [*effects, Enter(Mode.DISABLED, f"connected to {self.url} (firmware {firmware})")]

    def on_state(self, state: State, applied: object) -> list[Effect]:
        """A STATE while a command is pending: the confirmation it may be. `applied`: the generation the SETPOINT
        the MCU applied was sent under (its session tag)."""
        pending = self.pending
        if pending is None:
            return []
        if pending[1] == "enable":
            if state.enabled and self._take(applied, "enable") is not None:
                self.confirmed = True
                return [Settle(pending[0])]
            return []
        if not state.watchdog_tripped and state.fault is FaultCode.NONE:
            # STATEs already on their way when the CLEAR_FAULT went still carry the old fault bits.
            self._take(pending[0], "reset")
            return [Unlatch("fault cleared by request"), Settle(pending[0])]
        return []

    def on_refused(self, message: Message | None, tag: object, reason: NakReason) -> list[Effect]:
        """A NAK of `message`, sent under generation `tag` (None if the session no longer remembers it)."""
        if isinstance(message, Enable):
            generation = self._take(tag, "enable")
            if generation is None:
                return []  # refused under drives a newer command has replaced
            error = (FaultLatched("the MCU has a fault latched; POST /v1/reset") if reason is NakReason.FAULT_LATCHED
                     else ControllerError(f"the MCU refused ENABLE: {reason.name}"))
            # The hold SETPOINTs already sent will be refused too: a new generation makes that old news.
            return [*self.drives_changed("the MCU refused ENABLE"), Send(Disable()),
                    Enter(Mode.DISABLED, f"the MCU refused ENABLE: {reason.name}"), Settle(generation, error)]
        if tag != self.drives:
            return []  # a SETPOINT that crossed a DISABLE, say: refused under drives that are gone
        what = type(message).__name__ if message is not None else "a frame"
        return [Warn(f"the MCU refused {what}: {reason.name}")]

    def timed_out(self, generation: int) -> list[Effect]:
        """The timeout of the command of `generation`: the MCU never confirmed it."""
        if self._take(generation, "enable") is not None:
            return [*self.drives_changed("the MCU did not confirm ENABLE"), Send(Disable()),
                    Enter(Mode.DISABLED, "MCU did not confirm ENABLE"),
                    Settle(generation, ControllerError("the MCU did not confirm ENABLE in time"))]
        if self._take(generation, "reset") is not None:
            return [Settle(generation, ControllerError("the MCU did not clear its fault; is the cause still there?"))]
        return []


def fault_text(fault: FaultInfo | None) -> str:
    """A latched fault, as the refusals that it causes say it."""
    if fault is None:
        return "fault latched"
    return f"fault latched: {fault.code}: {fault.message}; POST /v1/reset clears it"
