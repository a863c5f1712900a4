"""What the HostSession tests (test_session_*.py) share: the u32 clock's modulus, a zero SETPOINT, frames decoded
from bytes and a STATE at any clock value.
"""

from __future__ import annotations

from protocol import FaultCode, Frame, State, codec

WRAP = 1 << 32
ZERO = (0.0,) * 6


def decode(name: str, data: bytes) -> list[Frame]:
    decoder = codec(name)[0]
    decoder.feed(data)
    return list(decoder)


def state_at(raw_us: int) -> State:
    return State(raw_us, 0, (2048, 2048, 2048, 2048, 2048, 2048), False, False, FaultCode.NONE)
