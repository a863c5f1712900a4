"""The command decider alone (pure): the enable rules and refusals, and the generation rule — a confirmation, a NAK
or a timeout acts only through the pending command of its own generation, which exists only while that
generation is the drives'.

Each guard has a test here that fails when it is removed: the superseding of a pending command by a change of the
drives (`drives_changed`), the generation a timeout, a NAK and a confirmation are matched by (`_take`), the
applied SETPOINT's tag that confirms an ENABLE, the tag of a SETPOINT NAK worth a warning.
"""

from __future__ import annotations

import contextlib
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinematics import Geometry, inverse
from protocol import ClearFault, Disable, Enable, FaultCode, NakReason, Setpoint, State
from service.core.decider import CommandDecider
from service.core.effects import Await, EndGoal, Enter, Hold, Latch, Send, Settle, StopMotion, Unlatch, Warn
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

GEOMETRY = Geometry.default()
HOME = GEOMETRY.home
MEASURED = PoseReading(HOME, tuple(inverse(GEOMETRY, HOME).drive_angles.tolist()))
TIMEOUT = 0.2


def decider() -> CommandDecider:
    return CommandDecider("mem://", GEOMETRY, TIMEOUT)


def state(*, enabled: bool = False, watchdog: bool = False, fault: FaultCode = FaultCode.NONE) -> State:
    return State(1000, 0, (2048,) * 6, enabled, watchdog, fault)


def enable(d: CommandDecider) -> int:
    effects = d.enable(Mode.DISABLED, True, MEASURED, None)
    awaited = [e for e in effects if isinstance(e, Await)]
    assert len(awaited) == 1
    return awaited[0].generation


def settled(effects: list[object]) -> dict[int, object]:
    return {e.generation: e.error for e in effects if isinstance(e, Settle)}


# ---------------------------------------------------------------------------------------------- the rules

def test_enable_holds_the_measured_pose_sends_enable_and_waits() -> None:
    d = decider()
    effects = d.enable(Mode.DISABLED, True, MEASURED, None)
    kinds = [type(e) for e in effects]
    assert kinds == [Hold, Send, Enter, Await]
    hold, send, enter, wait = effects
    assert isinstance(hold, Hold) and hold.pose is HOME and hold.angles == MEASURED.drive_angles
    assert isinstance(send, Send) and isinstance(send.message, Enable)
    assert enter == Enter(Mode.ENABLED, "enabled by request")
    assert wait == Await(d.drives, TIMEOUT) and d.pending and not d.confirmed


@pytest.mark.parametrize(("mode", "connected", "measured", "error"), [
    (Mode.DISCONNECTED, False, MEASURED, NotConnected),
    (Mode.DISABLED, False, MEASURED, NotConnected),
    (Mode.FAULT, True, MEASURED, FaultLatched),
    (Mode.DISABLED, True, None, NotConnected),
])
def test_enable_refusals_change_nothing(mode: Mode, connected: bool, measured: PoseReading | None,
                                        error: type[Exception]) -> None:
    d = decider()
    generation = d.generation
    with pytest.raises(error):
        d.enable(mode, connected, measured, FaultInfo("tracking_error", "drive 2", 0.0))
    assert d.generation == generation and not d.pending


def test_enable_outside_the_drive_limits_names_the_drive() -> None:
    d = decider()
    angles = list(MEASURED.drive_angles)
    angles[3] = math.radians(89.0)
    with pytest.raises(ControllerError, match=r"drive 3 at 89\.00°"):
        d.enable(Mode.DISABLED, True, PoseReading(HOME, tuple(angles)), None)
    assert not d.pending


def test_enable_while_enabled_does_nothing() -> None:
    d = decider()
    generation = d.generation
    assert d.enable(Mode.MOVING, True, MEASURED, None) == []
    assert d.generation == generation


def test_stop_refuses_without_enabled_drives_and_ends_whatever_moves() -> None:
    d = decider()
    with pytest.raises(NotEnabled):
        d.stop(Mode.DISABLED, None, False)
    with pytest.raises(FaultLatched, match="tracking_error"):
        d.stop(Mode.FAULT, FaultInfo("tracking_error", "drive 2", 0.0), False)
    assert d.stop(Mode.MOVING, None, True) == [StopMotion(), EndGoal("stopped")]
    # A goal in force with nothing left to move (it cannot happen now; if it did, stop must still end it).
    assert d.stop(Mode.MOVING, None, False) == [EndGoal("stopped"), Enter(Mode.ENABLED, "stopped")]
    assert d.stop(Mode.ENABLED, None, False) == []


def test_reset_with_the_link_up_clears_and_waits_for_a_clean_state() -> None:
    d = decider()
    effects = d.reset(Mode.FAULT, True, FaultInfo("stale_mcu", "no STATE", 0.0))
    assert [type(e) for e in effects] == [Send, Send, Await]
    assert [e.message for e in effects if isinstance(e, Send)] == [Disable(), ClearFault()]
    generation = d.drives
    assert d.on_state(state(watchdog=True, fault=FaultCode.WATCHDOG), None) == []  # in flight from before
    assert d.on_state(state(), None) == [Unlatch("fault cleared by request"), Settle(generation)]
    assert not d.pending


def test_reset_with_the_link_down_forgets_the_fault_and_without_one_does_nothing() -> None:
    d = decider()
    assert d.reset(Mode.DISCONNECTED, False, None) == []
    assert d.reset(Mode.DISABLED, True, None) == []
    assert d.reset(Mode.DISCONNECTED, False, FaultInfo("mcu_reset", "reset", 0.0)) == [
        Unlatch("fault cleared; link down")]
    with pytest.raises(NotConnected, match="starting over"):
        d.reset(Mode.FAULT, False, FaultInfo("mcu_reset", "reset", 0.0))


def test_connect_keeps_a_latched_fault_and_latches_the_mcus_own() -> None:
    latched = FaultInfo("stale_mcu", "no STATE for 60 ms", 0.0)
    assert decider().connected(latched, state(), "0.1.0") == [
        Enter(Mode.FAULT, "fault stale_mcu still latched from before the link was lost (POST /v1/reset clears it)")]
    (effect,) = decider().connected(None, state(watchdog=True, fault=FaultCode.WATCHDOG), "0.1.0")
    assert isinstance(effect, Latch) and effect.predates and effect.fault.code == "mcu_watchdog"
    assert "latched before this session" in effect.fault.message
    assert decider().connected(None, state(), "0.1.0") == [Enter(Mode.DISABLED, "connected to mem:// (firmware "
                                                                                 "0.1.0)")]


# ---------------------------------------------------------------------------------------------- the generation rule

def test_a_change_of_the_drives_supersedes_the_pending_command_at_once() -> None:
    d = decider()
    first = enable(d)
    effects = d.disable(Mode.ENABLED)
    assert list(settled(effects)) == [first] and isinstance(settled(effects)[first], Superseded)
    assert not d.pending


def test_an_old_enables_timeout_changes_nothing() -> None:
    d = decider()
    first = enable(d)
    d.disable(Mode.ENABLED)
    second = enable(d)
    assert d.timed_out(first) == []
    assert d.pending
    effects = d.timed_out(second)
    assert Enter(Mode.DISABLED, "MCU did not confirm ENABLE") in effects
    assert isinstance(settled(effects)[second], ControllerError)


def test_an_old_enables_nak_changes_nothing() -> None:
    d = decider()
    first = enable(d)
    d.disable(Mode.ENABLED)
    second = enable(d)
    assert d.on_refused(Enable(), first, NakReason.FAULT_LATCHED) == []
    assert d.pending
    effects = d.on_refused(Enable(), second, NakReason.FAULT_LATCHED)
    assert isinstance(settled(effects)[second], FaultLatched)
    assert Send(Disable()) in effects and Enter(Mode.DISABLED, "the MCU refused ENABLE: FAULT_LATCHED") in effects


def test_only_a_setpoint_of_the_enables_own_generation_confirms_it() -> None:
    """A STATE with the drives on that applied a SETPOINT from before the ENABLE (a DISABLE and this ENABLE still
    on the wire) is no confirmation."""
    d = decider()
    first = enable(d)
    d.disable(Mode.ENABLED)
    second = enable(d)
    assert d.on_state(state(enabled=True), first) == []
    assert d.on_state(state(enabled=True), None) == []
    assert d.on_state(state(enabled=False), second) == []
    assert d.on_state(state(enabled=True), second) == [Settle(second)]
    assert d.confirmed and not d.pending


def test_a_setpoint_nak_is_news_only_under_the_drives_it_was_sent_for() -> None:
    d = decider()
    old = enable(d)
    d.disable(Mode.ENABLED)
    assert d.on_refused(Setpoint((0.0,) * 6), old, NakReason.NOT_ENABLED) == []  # crossed the DISABLE
    current = enable(d)
    (warning,) = d.on_refused(Setpoint((0.0,) * 6), current, NakReason.OUT_OF_RANGE)
    assert isinstance(warning, Warn) and "OUT_OF_RANGE" in warning.message


# ---------------------------------------------------------------------------------------------- all of it, at random

ACTIONS = st.lists(st.one_of(
    st.tuples(st.just("enable")), st.tuples(st.just("disable")), st.tuples(st.just("reset")),
    st.tuples(st.just("fault")), st.tuples(st.just("link")), st.tuples(st.just("goal")),
    st.tuples(st.just("timeout"), st.integers(0, 12)),
    st.tuples(st.just("nak"), st.integers(0, 12)),
    st.tuples(st.just("state"), st.integers(0, 12), st.booleans(), st.booleans()),
), max_size=40)


@settings(max_examples=300, deadline=None)
@given(actions=ACTIONS)
def test_every_command_is_settled_once_and_only_its_own_outcomes_act(actions: list[tuple[object, ...]]) -> None:
    """Random commands, changes of the drives, and outcomes of any generation (old, current or never used):
    every command that waits is settled exactly once; an outcome of a generation that is not the pending one's
    decides nothing; at most one command waits; generations only grow."""
    d = decider()
    mode = Mode.DISABLED
    waiting: set[int] = set()
    done: set[int] = set()
    last = d.generation

    def apply(effects: list[object]) -> None:
        nonlocal mode
        for effect in effects:
            if isinstance(effect, Await):
                assert effect.generation not in waiting | done
                waiting.add(effect.generation)
            elif isinstance(effect, Settle):
                assert effect.generation in waiting, f"settled {effect.generation}, not waiting"
                waiting.discard(effect.generation)
                done.add(effect.generation)
            elif isinstance(effect, Enter):
                mode = effect.mode
            elif isinstance(effect, Latch):
                mode = Mode.FAULT
            elif isinstance(effect, Unlatch) and mode is Mode.FAULT:
                mode = Mode.DISABLED

    for action in actions:
        kind = action[0]
        pending_before = d.pending
        if kind == "enable":
            with contextlib.suppress(ControllerError):
                apply(d.enable(mode, mode is not Mode.DISCONNECTED, MEASURED, None))
        elif kind == "disable":
            apply(d.disable(mode))
        elif kind == "reset":
            with contextlib.suppress(ControllerError):
                apply(d.reset(mode, mode is not Mode.DISCONNECTED, None if mode is not Mode.FAULT else
                              FaultInfo("x", "y", 0.0)))
        elif kind == "fault":
            if mode not in (Mode.FAULT, Mode.DISCONNECTED):
                apply([*d.drives_changed("a fault"), Latch(_fault())])
        elif kind == "link":
            apply(d.drives_changed("the link was lost"))
            mode = Mode.DISCONNECTED
        elif kind == "goal":
            d.command()
        else:
            generation = int(action[1])  # type: ignore[call-overload]
            if kind == "timeout":
                effects = d.timed_out(generation)
            elif kind == "nak":
                effects = d.on_refused(Enable(), generation, NakReason.FAULT_LATCHED)
            else:
                effects = d.on_state(state(enabled=bool(action[2]), watchdog=bool(action[3])), generation)
            own = pending_before is not None and (pending_before[0] == generation or (
                kind == "state" and pending_before[1] == "reset"))
            if not own:
                assert effects == [], (action, pending_before, effects)
            apply(effects)
        assert len(waiting) <= 1 and (d.pending is None) == (not waiting), (waiting, d.pending)
        assert d.generation >= last
        last = d.generation


def _fault() -> object:
    from service.core.safety import Fault

    return Fault("tracking_error", "drive 1")
