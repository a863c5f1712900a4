"""The Zenoh bus's errors: one root, a subclass per cause, each naming what it is about."""

from __future__ import annotations

__all__ = ["BusConfigError", "BusError", "InvalidRobotName", "SessionOpenError"]


class BusError(Exception):
    """Root of every error raised by `service.bus`."""


class BusConfigError(BusError, ValueError):
    """A Zenoh setting is wrong. `.field` names the setting (``mode``, ``listen[0]``, ``connect[1]``...)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"zenoh {field}: {message}")
        self.field = field


class InvalidRobotName(BusConfigError):
    """The robot name cannot be a Zenoh key segment (it would form a wildcard, a separator or nothing)."""

    def __init__(self, name: object) -> None:
        super().__init__("robot", f"{name!r} must be 1-64 letters, digits, '-' or '_'")
        self.name = name


class SessionOpenError(BusError):
    """Zenoh refused to open a session (port in use, unsupported transport...)."""
