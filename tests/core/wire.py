"""The MCU's end of an in-memory wire (tests/core/harness.py's): a `SimulatedMCU` behind the real codec, as the
simulator's runner drives it minus the I/O, and the faults a cable or a broken link adds, both ways.

Faults are queued and apply to the next frames. MCU → host (`up_faults`, `(kind, arg)`): `drop`, `duplicate`,
`replay` (an older STATE of the same boot, `arg` STATEs back at most, after this frame), `swap` (this frame after
the next), `flip` (one byte, picked by `arg`). Host → MCU (`down_faults`, `(kind, type)`): `drop` or `duplicate`
the next frame of that message type (None: of any). `block`, a predicate, loses every host frame it is true for;
`up_delay` holds the MCU's frames back that many ticks (frames in flight).

A replay stays within one boot of the MCU: a STATE from before an MCU reset cannot be told from a current one in
protocol 1.x (STATE carries no boot id, and the clock restarts at a reset, so an old STATE can be stamped later than
the current ones). The host drops replays within a boot by their time; across a reset that needs a boot id on the
wire (docs/protocol.md, "Known limits").
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

from protocol import Message, Setpoint, codec
from service.sim import SimulatedMCU

__all__ = ["McuWire"]


class McuWire:
    """The wire between the host and `mcu`.

    Args:
        mcu: the device.
        codec_name: the wire mode (`protocol.codec`).
    """

    def __init__(self, mcu: SimulatedMCU, codec_name: str) -> None:
        self.mcu = mcu
        self._decoder, self._encoder = codec(codec_name)
        self._seq = 0
        self.states_sent: list[bytes] = []  # every STATE the MCU sent, encoded
        self._boot = 0  # index in states_sent of the current boot's first STATE
        self._resets = mcu.counters.resets
        self.up_faults: deque[tuple[str, int]] = deque()
        self.down_faults: deque[tuple[str, type[Message] | None]] = deque()
        self.block: Callable[[Message], bool] | None = None
        self.up_delay = 0
        self.setpoints_lost = 0  # SETPOINTs the host sent that the MCU never got
        self._to_mcu: list[bytes] = []
        self._in_flight: deque[list[bytes]] = deque()
        self._held: bytes | None = None  # a frame a `swap` holds back until the next one has gone

    def to_mcu(self, data: bytes) -> None:
        """Host bytes on their way: the MCU handles them at the start of its next tick."""
        self._to_mcu.append(data)

    def tick(self, ns: int) -> list[bytes]:
        """One period of the MCU's timer: it handles the host's frames, `ns` pass, it sends its STATE (once
        configured). Returns the frames that reach the host now, one frame per item."""
        up = self._deliver()
        if self.mcu.counters.resets != self._resets:
            self._resets, self._boot = self.mcu.counters.resets, len(self.states_sent)
        configured = self.mcu.rate_hz is not None
        self.mcu.advance_ns(ns)
        if configured:
            data = self._frame(self.mcu.state())
            self.states_sent.append(data)
            up.append(data)
        self._in_flight.append(self._mangle(up))
        arrived: list[bytes] = []
        while len(self._in_flight) > self.up_delay:
            arrived += self._in_flight.popleft()
        return arrived

    def _deliver(self) -> list[bytes]:
        """Hand the MCU what the host wrote, after the host → MCU faults; the encoded replies."""
        pending, self._to_mcu = self._to_mcu, []
        replies: list[bytes] = []
        for data in pending:
            self._decoder.feed(data)
            for frame in self._decoder:
                for _ in range(self._copies(frame.message)):
                    replies += [self._frame(r) for r in self.mcu.handle(frame)]
            while (refusal := self._decoder.next_refusal()) is not None:
                replies.append(self._frame(refusal.nak()))
        return replies

    def _copies(self, message: Message) -> int:
        """How many times the MCU gets this frame: 0 (lost), 1, or 2 (duplicated)."""
        copies = 1
        if self.block is not None and self.block(message):
            copies = 0
        elif self.down_faults:
            kind, only = self.down_faults[0]
            if only is None or isinstance(message, only):
                self.down_faults.popleft()
                copies = 0 if kind == "drop" else 2
        if copies == 0 and isinstance(message, Setpoint):
            self.setpoints_lost += 1
        return copies

    def _frame(self, message: Message) -> bytes:
        data = self._encoder.encode(message, self._seq)
        self._seq = (self._seq + 1) & 0xFFFF
        return data

    def _mangle(self, frames: list[bytes]) -> list[bytes]:
        """This tick's MCU → host frames after the queued faults, in order."""
        out: list[bytes] = []
        for data in frames:
            kind, arg = self.up_faults.popleft() if self.up_faults else ("", 0)
            if kind == "drop":
                continue
            if kind == "swap" and self._held is None:
                self._held = data
                continue
            out.append(_flipped(data, arg) if kind == "flip" else data)
            if kind == "duplicate":
                out.append(data)
            if kind == "replay" and len(self.states_sent) > self._boot:
                out.append(self.states_sent[max(self._boot, len(self.states_sent) - 1 - arg)])
            if self._held is not None:
                out.append(self._held)
                self._held = None
        return out


def _flipped(data: bytes, arg: int) -> bytes:
    """`data` with one byte other than the frame's delimiter changed, and not into a delimiter (which would cut
    the frame in two rather than corrupt it)."""
    out = bytearray(data)
    i = arg % max(1, len(out) - 1)
    mask = (arg >> 8) % 255 + 1
    if out[i] ^ mask == 0:
        mask ^= 0x03
    out[i] ^= mask
    return bytes(out)
