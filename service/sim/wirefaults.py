"""What `service.sim.proxy.FaultProxy` does to a byte stream, with no sockets: seeded faults, stalls, replays.

A `Line` is one direction's settings, random source, stall clock and counters; a `Stream` is one direction of one
connection: the bytes waiting for their destination, and the recent complete frames of the clean stream that
`Stream.replay` can send again. Times are the caller's (`time.monotonic()` in the proxy), so this is testable with
made-up ones.
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass, field, fields, replace

import numpy as np

__all__ = ["DIRECTIONS", "Line", "LineCounters", "LineFaults", "Replayed", "Stream", "flip_bits"]

DIRECTIONS = ("down", "up")  # down: upstream → client (MCU → host); up: client → upstream (host → MCU)
# A frame longer than this without its delimiter is not a framed stream: the partial frame is forgotten.
_MAX_FRAME = 1 << 16
_HISTORY_FRAMES = 50_000


@dataclass(frozen=True, slots=True)
class LineFaults:
    """What the proxy does to one direction.

    Attributes:
        dup: probability that a chunk is delivered twice.
        drop: probability that a chunk is not delivered.
        flip: probability that a bit is inverted, per bit.
        stall_s: length of a periodic stall (all traffic of the direction held), seconds.
        stall_every_s: period of those stalls, seconds; 0: none.

    Raises:
        ValueError: a probability outside [0, 1], a negative or infinite time.
    """

    dup: float = 0.0
    drop: float = 0.0
    flip: float = 0.0
    stall_s: float = 0.0
    stall_every_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("dup", "drop", "flip"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} is a probability in [0, 1], got {value!r}")
        for name in ("stall_s", "stall_every_s"):
            value = getattr(self, name)
            if not 0.0 <= value < float("inf"):
                raise ValueError(f"{name} must be finite and >= 0 seconds, got {value!r}")


@dataclass(frozen=True, slots=True)
class LineCounters:
    """What the proxy did to one direction: chunks and bytes read from the source, and each fault applied."""

    chunks: int = 0
    bytes: int = 0
    duplicated: int = 0
    dropped: int = 0
    bits_flipped: int = 0
    stalls: int = 0
    replays: int = 0


@dataclass(frozen=True, slots=True)
class Replayed:
    """The frame that was sent again (delimiter included), and how long before the replay it first passed."""

    frame: bytes
    age_s: float


class Line:
    """One direction's faults, random source, stall and counters; shared by every connection. Not thread-safe.

    Args:
        faults: the faults at start.
        rng: the random source of this direction alone, so its draws do not depend on the other's traffic.
    """

    def __init__(self, faults: LineFaults, rng: np.random.Generator) -> None:
        self.faults = faults
        self.rng = rng
        self.counts = {f.name: 0 for f in fields(LineCounters)}
        self.hold_until = 0.0
        self.next_stall: float | None = None

    def configure(self, **changes: float) -> LineFaults:
        """Replace some fields of `faults`; a periodic stall then counts its period from the next `tick`.

        Raises:
            ValueError: an unknown field or a value out of range.
        """
        names = {f.name for f in fields(LineFaults)}
        if unknown := set(changes) - names:
            raise ValueError(f"unknown fault fields {sorted(unknown)}; known: {sorted(names)}")
        self.faults = replace(self.faults, **changes)
        self.next_stall = None
        return self.faults

    def stall(self, now: float, seconds: float) -> None:
        """Hold the direction's traffic from `now` for `seconds` (a stall under way is extended, not shortened)."""
        self.hold_until = max(self.hold_until, now + seconds)
        self.counts["stalls"] += 1

    def held(self, now: float) -> bool:
        return now < self.hold_until

    def tick(self, now: float) -> float | None:
        """Start a periodic stall that fell due; returns when the next one is due (None: no periodic stalls)."""
        f = self.faults
        if not (f.stall_s > 0 and f.stall_every_s > 0):
            self.next_stall = None
        elif self.next_stall is None:
            self.next_stall = now + f.stall_every_s
        elif now >= self.next_stall:
            self.stall(now, f.stall_s)
            # The next period starts after this stall, so stalls never merge into one.
            self.next_stall = max(self.next_stall + f.stall_every_s, now + f.stall_s)
        return self.next_stall

    def counters(self) -> LineCounters:
        return LineCounters(**self.counts)


@dataclass
class Stream:
    """One direction of one connection: what waits for the destination, and the clean stream's recent frames.

    Args:
        delimiter: the byte that ends a frame (0x00 binary, 0x0A text mode).
        history_s: how long a frame stays available to `replay`.
    """

    delimiter: int = 0x00
    history_s: float = 10.0
    out: bytearray = field(default_factory=bytearray)
    _partial: bytearray = field(default_factory=bytearray)
    _history: deque[tuple[float, bytes]] = field(default_factory=lambda: deque(maxlen=_HISTORY_FRAMES))
    _at_boundary: bool = True  # what was queued so far ends with a delimiter: a whole frame may go in here
    _pending: list[bytes] = field(default_factory=list)  # replays waiting for the next boundary

    def take(self, line: Line, data: bytes, now: float) -> None:
        """A chunk read from the source at `now`: remember its frames, apply `line`'s faults, queue the result."""
        self._remember(data, now)
        counts, f = line.counts, line.faults
        counts["chunks"] += 1
        counts["bytes"] += len(data)
        if f.drop and line.rng.random() < f.drop:
            counts["dropped"] += 1
            return
        if f.flip:
            data, flipped = flip_bits(line.rng, data, f.flip)
            counts["bits_flipped"] += flipped
        copies = 1
        if f.dup and line.rng.random() < f.dup:
            counts["duplicated"] += 1
            copies = 2
        for _ in range(copies):
            self._queue(data)

    def replay(self, line: Line, age_s: float, now: float) -> Replayed | None:
        """Queue again the clean frame that passed closest to `age_s` before `now`, at the next frame boundary.

        Returns:
            The frame chosen, or None if no frame is remembered.
        """
        if not self._history:
            return None
        times = [t for t, _ in self._history]
        target = now - age_s
        i = bisect.bisect_left(times, target)
        j = min((k for k in (i - 1, i) if 0 <= k < len(times)), key=lambda k: abs(times[k] - target))
        stamp, frame = self._history[j]
        self._pending.append(frame)
        self._queue(b"")
        line.counts["replays"] += 1
        return Replayed(frame, now - stamp)

    def _remember(self, data: bytes, now: float) -> None:
        """Cut the clean stream into frames, each stamped with the time it was complete."""
        self._partial += data
        while (end := self._partial.find(self.delimiter)) >= 0:
            frame = bytes(self._partial[: end + 1])
            del self._partial[: end + 1]
            if len(frame) > 1:  # a lone delimiter (a host's flush) is no frame to replay
                self._history.append((now, frame))
        if len(self._partial) > _MAX_FRAME:
            self._partial.clear()
        while self._history and now - self._history[0][0] > self.history_s:
            self._history.popleft()

    def _queue(self, data: bytes) -> None:
        """Queue `data` for the destination, slipping pending replays in at its first frame boundary."""
        if self._pending:
            if self._at_boundary:
                cut = 0
            else:
                end = data.find(self.delimiter)
                cut = -1 if end < 0 else end + 1
            if cut >= 0:
                self.out += data[:cut]
                for frame in self._pending:
                    self.out += frame
                self._pending.clear()
                data = data[cut:]
                self._at_boundary = True
        if data:
            self.out += data
            self._at_boundary = data[-1] == self.delimiter


def flip_bits(rng: np.random.Generator, data: bytes, p: float) -> tuple[bytes, int]:
    """`data` with each bit inverted with probability `p`.

    Returns:
        The bytes, and how many bits were inverted.
    """
    bits = 8 * len(data)
    n = int(rng.binomial(bits, p))
    if n == 0:
        return data, 0
    positions = rng.choice(bits, size=n, replace=False)
    buf = np.frombuffer(data, dtype=np.uint8).copy()
    np.bitwise_xor.at(buf, positions >> 3, (1 << (positions & 7)).astype(np.uint8))
    return buf.tobytes(), n
