"""A HostSession wired to a SimulatedMCU in memory: no port, no thread, no clock (time passes by `tick`).

The MCU end is what the simulator's runner does around `SimulatedMCU`, minus the I/O: host bytes go through
the codec's decoder into `mcu.handle(frame)`, frames it cannot decode are NAKed from the decoder's refusals,
and its replies and STATEs are encoded with its own sequence counter. Each call returns the MCU → host bytes,
so a test can deliver, drop, repeat or reorder them before `session.receive`.
"""

from __future__ import annotations

from protocol import HostSession, Message, SessionEvent, StateReceived, Synced, codec
from service.sim import SimulatedMCU


class Pair:
    """One host session and one simulated MCU, talking through the real codec in both directions."""

    def __init__(self, codec_name: str = "binary", *, mcu: SimulatedMCU | None = None, **session: object) -> None:
        self.session = HostSession(codec_name, **session)  # type: ignore[arg-type]
        self.mcu = mcu if mcu is not None else SimulatedMCU(noise_counts=0.0)
        self.decoder, self.encoder = codec(codec_name)
        self.mcu_seq = 0

    def mcu_frame(self, message: Message) -> bytes:
        """`message` as the MCU would send it, with the MCU's next sequence number."""
        data = self.encoder.encode(message, self.mcu_seq)
        self.mcu_seq = (self.mcu_seq + 1) & 0xFFFF
        return data

    def to_mcu(self, data: bytes) -> bytes:
        """Deliver host bytes to the MCU; return the bytes of its answers (HELLO reply, NAKs)."""
        self.decoder.feed(data)
        out = b""
        for frame in self.decoder:
            for reply in self.mcu.handle(frame):
                out += self.mcu_frame(reply)
        while (refusal := self.decoder.next_refusal()) is not None:
            out += self.mcu_frame(refusal.nak())
        return out

    def exchange(self, data: bytes) -> list[SessionEvent]:
        """Deliver host bytes to the MCU and its answers straight back to the session."""
        return self.session.receive(self.to_mcu(data))

    def tick(self) -> bytes:
        """One period of the MCU's timer passes; the bytes of the STATE it sends (none before CONFIG)."""
        rate = self.mcu.rate_hz
        if rate is None:
            return b""
        self.mcu.advance_ns(1_000_000_000 // rate)
        return self.mcu_frame(self.mcu.state())

    def states(self, n: int) -> list[StateReceived]:
        """Run `n` ticks, delivering each STATE at once; the StateReceived events (one per tick expected)."""
        got: list[StateReceived] = []
        for _ in range(n):
            for event in self.session.receive(self.tick()):
                assert isinstance(event, StateReceived), event
                got.append(event)
        return got

    def start(self, rate_hz: int = 500, watchdog_ms: int = 50) -> StateReceived:
        """HELLO, CONFIG, and the first STATE: the session is RUNNING. Returns that first StateReceived."""
        events = self.exchange(self.session.hello())
        assert len(events) == 1 and isinstance(events[0], Synced), events
        assert self.exchange(self.session.configure(rate_hz, watchdog_ms)) == []
        (first,) = self.states(1)
        assert first.first
        return first
