"""The numbers the wire gives meaning to: the protocol version, the type byte of each message, fault codes and
NAK reasons.

Fault codes and NAK reasons are open: a code a newer peer sends (a minor version adds, never changes) is kept as an
``UNKNOWN_<n>`` member rather than refused. The messages that carry them are in ``_messages``.
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["PROTOCOL_VERSION", "FaultCode", "MessageType", "NakReason"]

PROTOCOL_VERSION: tuple[int, int] = (1, 1)
"""(major, minor). Peers with different majors refuse to run; minors only add, never change."""

_MAJOR_NIBBLE = PROTOCOL_VERSION[0] << 4


class MessageType(IntEnum):
    """Type byte of each message: ``0x10`` (major 1) | message code; codes 0x8–0xF flow MCU → host."""

    HELLO = _MAJOR_NIBBLE | 0x1
    CONFIG = _MAJOR_NIBBLE | 0x2
    ENABLE = _MAJOR_NIBBLE | 0x3
    DISABLE = _MAJOR_NIBBLE | 0x4
    SETPOINT = _MAJOR_NIBBLE | 0x5
    CLEAR_FAULT = _MAJOR_NIBBLE | 0x6
    HELLO_REPLY = _MAJOR_NIBBLE | 0x9
    STATE = _MAJOR_NIBBLE | 0xA
    NAK = _MAJOR_NIBBLE | 0xB


class _OpenEnum(IntEnum):
    """An IntEnum that accepts codes a newer peer may send, as ``UNKNOWN_<n>`` pseudo-members.

    A firmware that adds a fault code or a NAK reason in a minor version must not make an older host
    drop every STATE: the value survives, compares as its integer, and is still non-zero (a fault).
    """

    @classmethod
    def _missing_(cls, value: object) -> _OpenEnum | None:
        if not isinstance(value, int) or not 0 <= value <= 0xFF:
            return None
        member = int.__new__(cls, value)
        member._name_ = f"UNKNOWN_{value}"
        member._value_ = value
        return member


class FaultCode(_OpenEnum):
    """Latched fault reported in STATE; anything but NONE keeps the drives disabled until CLEAR_FAULT."""

    NONE = 0
    WATCHDOG = 1
    DRIVE_STALL = 2
    OVERCURRENT = 3
    INTERNAL = 4


class NakReason(_OpenEnum):
    """Why the MCU refused a frame (0 is reserved and never sent)."""

    UNKNOWN_TYPE = 1
    BAD_PAYLOAD = 2
    VERSION_MISMATCH = 3
    HELLO_REQUIRED = 4
    NOT_CONFIGURED = 5
    FAULT_LATCHED = 6
    NOT_ENABLED = 7
    OUT_OF_RANGE = 8


# Enum construction goes through EnumMeta.__call__, which is slow for a 1 kHz decode path.
_FAULTS: tuple[FaultCode, ...] = tuple(FaultCode(v) for v in range(256))
_REASONS: tuple[NakReason, ...] = tuple(NakReason(v) for v in range(256))
