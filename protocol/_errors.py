"""The protocol's exceptions: one root, split by who broke the rules (h11's local/remote), then by cause.

Decoders never raise these for bad wire bytes (they count and resynchronise); the strict
single-frame functions (:func:`protocol.decode_frame`, :meth:`Message.unpack`) and the encoders do.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # _messages imports this module: the reason's type is only needed by the checker
    from protocol._messages import NakReason

__all__ = [
    "CRCError",
    "ChannelMismatch",
    "ConfigRefused",
    "EncodeError",
    "FramingError",
    "LocalProtocolError",
    "PayloadError",
    "PayloadSizeError",
    "ProtocolError",
    "RemoteProtocolError",
    "UnknownCodecError",
    "UnknownMessageType",
    "VersionMismatch",
]


class ProtocolError(Exception):
    """Root of every error raised by :mod:`protocol`."""


class LocalProtocolError(ProtocolError):
    """We were about to do something the protocol forbids (the bytes never left this process)."""


class RemoteProtocolError(ProtocolError):
    """The peer sent bytes that break the protocol."""


class EncodeError(LocalProtocolError, ValueError):
    """A message cannot be put on the wire; ``field`` names the offending field (e.g. ``"angles[3]"``)."""

    def __init__(self, message_type: str, field: str, reason: str) -> None:
        self.message_type = message_type
        self.field = field
        self.reason = reason
        super().__init__(f"cannot encode {message_type}.{field}: {reason}")


class UnknownCodecError(LocalProtocolError, ValueError):
    """``codec(name)`` was asked for a wire mode that does not exist."""

    def __init__(self, name: str, known: tuple[str, ...]) -> None:
        self.name = name
        self.known = known
        super().__init__(f"unknown codec {name!r}; known: {', '.join(known)}")


class FramingError(RemoteProtocolError):
    """A delimited chunk is not a frame: invalid COBS, too short, or longer than the maximum frame size."""


class CRCError(RemoteProtocolError):
    """The frame's CRC-16 (binary) or ``*XX`` checksum (text) does not match (``received`` -1: missing)."""

    def __init__(self, expected: int, received: int) -> None:
        self.expected = expected
        self.received = received
        if received < 0:
            super().__init__(f"checksum missing (computed 0x{expected:04X}) and required")
        else:
            super().__init__(f"checksum mismatch: computed 0x{expected:04X}, frame carries 0x{received:04X}")


class UnknownMessageType(RemoteProtocolError):
    """The frame is intact but its type (binary type byte or text tag) is not one this version knows."""

    def __init__(self, type_code: int | str, seq: int) -> None:
        self.type_code = type_code
        self.seq = seq
        shown = f"0x{type_code:02X}" if isinstance(type_code, int) else repr(type_code)
        super().__init__(f"unknown message type {shown} (seq {seq})")


class PayloadSizeError(RemoteProtocolError):
    """The payload length (bytes, or field count in text mode) differs from the message type's fixed size."""

    def __init__(self, message_type: str, expected: int, received: int) -> None:
        self.message_type = message_type
        self.expected = expected
        self.received = received
        # Filled in by the frame decoder, which knows the header the payload came with (for the NAK).
        self.type_code: int | None = None
        self.seq: int | None = None
        super().__init__(f"{message_type} payload has size {received}, the protocol fixes it at {expected}")


class PayloadError(RemoteProtocolError):
    """The payload has the right size but a field does not parse (text mode) or is out of its range."""

    def __init__(self, message_type: str, field: str, reason: str) -> None:
        self.message_type = message_type
        self.field = field
        self.reason = reason
        self.type_code: int | None = None
        self.seq: int | None = None
        super().__init__(f"bad {message_type}.{field}: {reason}")


class VersionMismatch(ProtocolError):
    """Host and MCU speak different protocol major versions and must not run together.

    ``remote`` is None when the MCU refused our HELLO (NAK VERSION_MISMATCH) without saying its version.
    """

    def __init__(self, local: tuple[int, int], remote: tuple[int, int] | None) -> None:
        self.local = local
        self.remote = remote
        if remote is None:
            super().__init__(
                f"protocol version mismatch: this host speaks {local[0]}.{local[1]} and the MCU refused it "
                "(NAK VERSION_MISMATCH) without saying its own version; the major versions must be equal"
            )
        else:
            super().__init__(
                f"protocol version mismatch: this host speaks {local[0]}.{local[1]}, "
                f"the MCU speaks {remote[0]}.{remote[1]}; the major versions must be equal"
            )


class ChannelMismatch(RemoteProtocolError):
    """The MCU's HELLO reply reports another number of drives than this host controls."""

    def __init__(self, expected: int, received: int) -> None:
        self.expected = expected
        self.received = received
        super().__init__(f"the MCU drives {received} channels, this host controls {expected}")


class ConfigRefused(RemoteProtocolError):
    """The MCU NAKed the CONFIG that was to start the session; the message names the values and the reason."""

    def __init__(self, rate_hz: int, watchdog_ms: int, reason: NakReason) -> None:
        self.rate_hz = rate_hz
        self.watchdog_ms = watchdog_ms
        self.reason = reason
        hint = ""
        if reason.name == "OUT_OF_RANGE":
            # The ranges of docs/protocol.md section 3, so the operator sees which rule the pair broke.
            hint = " (1 <= rate_hz <= the MCU's maximum, 10 <= watchdog_ms <= 10000, watchdog_ms * rate_hz >= 2000)"
        super().__init__(
            f"the MCU refused CONFIG rate_hz={rate_hz} watchdog_ms={watchdog_ms}: NAK {reason.name}{hint}"
        )
