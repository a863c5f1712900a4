"""The mode machine: exactly the table's transitions, and no way from a fault back to powered drives except
through `disabled` (a reset the MCU confirmed)."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.core.modes import TRANSITIONS, IllegalTransition, ModeChange, ModeMachine, is_enabled
from service.model import Mode

PAIRS = list(itertools.permutations(Mode, 2))
ILLEGAL = [pair for pair in PAIRS if pair not in TRANSITIONS]
EXPECTED = {
    (Mode.DISCONNECTED, Mode.DISABLED),
    (Mode.DISCONNECTED, Mode.FAULT),  # connected with a fault latched (before the link was lost, or by the MCU)
    (Mode.DISABLED, Mode.ENABLED),
    (Mode.ENABLED, Mode.MOVING),
    (Mode.MOVING, Mode.ENABLED),
    (Mode.ENABLED, Mode.DISABLED),
    (Mode.MOVING, Mode.DISABLED),
    (Mode.DISABLED, Mode.FAULT),
    (Mode.ENABLED, Mode.FAULT),
    (Mode.MOVING, Mode.FAULT),
    (Mode.FAULT, Mode.DISABLED),
    (Mode.DISABLED, Mode.DISCONNECTED),
    (Mode.ENABLED, Mode.DISCONNECTED),
    (Mode.MOVING, Mode.DISCONNECTED),
    (Mode.FAULT, Mode.DISCONNECTED),
}


def _id(pair: tuple[Mode, Mode]) -> str:
    return f"{pair[0].value}->{pair[1].value}"


def test_the_table_is_the_documented_one() -> None:
    """A pair added to or dropped from the table is a change of the safety design: it must show up here."""
    assert set(TRANSITIONS) == EXPECTED


@pytest.mark.parametrize("pair", ILLEGAL, ids=_id)
def test_a_pair_not_in_the_table_raises_naming_both_modes(pair: tuple[Mode, Mode]) -> None:
    previous, mode = pair
    machine = ModeMachine(previous)
    assert not machine.allows(mode)
    with pytest.raises(IllegalTransition) as caught:
        machine.go(mode, "a bug in the core")
    message = str(caught.value)
    assert f"{previous.value} -> {mode.value}" in message and "a bug in the core" in message
    assert caught.value.previous is previous and caught.value.mode is mode
    assert machine.mode is previous  # refused: nothing changed


@pytest.mark.parametrize("pair", sorted(TRANSITIONS), ids=_id)
def test_a_pair_in_the_table_works(pair: tuple[Mode, Mode]) -> None:
    previous, mode = pair
    machine = ModeMachine(previous)
    assert machine.allows(mode)
    change = machine.go(mode, "why")
    assert change == ModeChange(previous, mode, "why")
    assert machine.mode is mode
    assert machine.enabled is is_enabled(mode)


@pytest.mark.parametrize("mode", list(Mode))
def test_a_mode_to_itself_is_no_change(mode: Mode) -> None:
    machine = ModeMachine(mode)
    assert machine.allows(mode)
    assert machine.go(mode, "again") is None
    assert machine.mode is mode


def test_starts_disconnected() -> None:
    assert ModeMachine().mode is Mode.DISCONNECTED and not ModeMachine().enabled


@pytest.mark.parametrize("mode", list(Mode))
def test_enabled_exactly_in_enabled_and_moving(mode: Mode) -> None:
    assert is_enabled(mode) is (mode in (Mode.ENABLED, Mode.MOVING))
    assert ModeMachine(mode).enabled is is_enabled(mode)


def _reachable(start: Mode, avoiding: Mode) -> set[Mode]:
    seen, frontier = {start}, [start]
    while frontier:
        here = frontier.pop()
        for previous, mode in TRANSITIONS:
            if previous is here and mode is not avoiding and mode not in seen:
                seen.add(mode)
                frontier.append(mode)
    return seen


def test_no_way_from_fault_to_powered_drives_without_disabled() -> None:
    reachable = _reachable(Mode.FAULT, avoiding=Mode.DISABLED)
    assert not reachable & {Mode.ENABLED, Mode.MOVING}, reachable


def test_powered_drives_come_only_from_disabled_or_each_other() -> None:
    """Enabling is only ever from `disabled`: never straight after a connect or a fault."""
    into_powered = {previous for previous, mode in TRANSITIONS if is_enabled(mode) and not is_enabled(previous)}
    assert into_powered == {Mode.DISABLED}


@settings(max_examples=100, deadline=None, derandomize=True, database=None)
@given(st.data(), st.integers(1, 40))
def test_random_walks_only_take_table_pairs(data: st.DataObject, steps: int) -> None:
    """Whatever the core asks (mostly a mode the table allows, so that walks get far; sometimes any mode), the
    machine's history is made of table pairs, and refused asks change nothing."""
    machine = ModeMachine()
    visited: list[tuple[Mode, Mode]] = []
    for _ in range(steps):
        before = machine.mode
        allowed = sorted(mode for previous, mode in TRANSITIONS if previous is before)
        target = data.draw(st.sampled_from(allowed) | st.sampled_from(list(Mode)))
        try:
            change = machine.go(target, "walk")
        except IllegalTransition:
            assert (before, target) not in TRANSITIONS and target is not before
            assert machine.mode is before
            continue
        if change is None:
            assert target is before
        else:
            assert (change.previous, change.mode) == (before, target) and machine.mode is target
            visited.append((before, target))
    assert all(pair in TRANSITIONS for pair in visited)
    # Every time the drives came on after a fault, a `disabled` came between.
    last_fault = last_disabled = -1
    for i, (_, mode) in enumerate(visited):
        if mode is Mode.FAULT:
            last_fault = i
        elif mode is Mode.DISABLED:
            last_disabled = i
        elif is_enabled(mode) and last_fault >= 0:
            assert last_disabled > last_fault
