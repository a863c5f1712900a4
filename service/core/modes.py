"""The controller's mode machine as a table: which mode may follow which, and nothing else.

The control core changes mode only through `ModeMachine.go`. A transition the table does not list is a bug in the
core, never a user's mistake (users get `ControllerError`s before any transition is attempted), so it raises
`IllegalTransition` instead of being ignored: a robot that silently went from `fault` to `enabled` would be the
worst kind of bug.
"""

from __future__ import annotations

from dataclasses import dataclass

from service.model import Mode

__all__ = ["TRANSITIONS", "IllegalTransition", "ModeChange", "ModeMachine", "is_enabled"]

_D, _OFF, _ON, _MOV, _F = Mode.DISCONNECTED, Mode.DISABLED, Mode.ENABLED, Mode.MOVING, Mode.FAULT

TRANSITIONS: frozenset[tuple[Mode, Mode]] = frozenset({
    (_D, _OFF),  # link up and handshake done: drives off whatever the MCU was doing
    (_D, _F),  # link up with a fault latched: from before the link was lost, or by the MCU before the session
    (_OFF, _ON),  # enable
    (_ON, _MOV),  # a goal (one replacing a moving goal stays moving: no change)
    (_MOV, _ON),  # arrived, or stopped
    (_ON, _OFF), (_MOV, _OFF),  # disable, an unconfirmed ENABLE, the MCU refusing ENABLE
    (_OFF, _F), (_ON, _F), (_MOV, _F),  # any fault
    (_F, _OFF),  # reset, confirmed by the MCU
    (_OFF, _D), (_ON, _D), (_MOV, _D), (_F, _D),  # link lost, in any mode
})
"""(from, to) pairs the core may take; a mode to itself is always allowed and is no change."""

_ENABLED = frozenset({_ON, _MOV})


def is_enabled(mode: Mode) -> bool:
    """True in the modes where the drives are (meant to be) powered and SETPOINTs flow."""
    return mode in _ENABLED


class IllegalTransition(RuntimeError):
    """The core tried a transition the table does not allow: a bug, reported with both modes and the reason."""

    def __init__(self, previous: Mode, mode: Mode, reason: str) -> None:
        super().__init__(f"illegal mode transition {previous.value} -> {mode.value} ({reason})")
        self.previous = previous
        self.mode = mode


@dataclass(frozen=True, slots=True)
class ModeChange:
    """One transition that happened."""

    previous: Mode
    mode: Mode
    reason: str


class ModeMachine:
    """The current mode, changed only along `TRANSITIONS`."""

    __slots__ = ("_mode",)

    def __init__(self, mode: Mode = Mode.DISCONNECTED) -> None:
        self._mode = mode

    @property
    def mode(self) -> Mode:
        return self._mode

    @property
    def enabled(self) -> bool:
        return self._mode in _ENABLED

    def allows(self, mode: Mode) -> bool:
        return mode is self._mode or (self._mode, mode) in TRANSITIONS

    def go(self, mode: Mode, reason: str) -> ModeChange | None:
        """Move to `mode`; None when already there. Raises `IllegalTransition` for a pair not in the table."""
        previous = self._mode
        if mode is previous:
            return None
        if (previous, mode) not in TRANSITIONS:
            raise IllegalTransition(previous, mode, reason)
        self._mode = mode
        return ModeChange(previous, mode, reason)
