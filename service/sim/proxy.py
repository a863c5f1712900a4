"""`FaultProxy`: a TCP relay that breaks the wire on purpose, between a host's ``socket://`` link and the simulator.

Each accepted client is connected to the upstream (``hexapod sim --listen``) and the bytes are forwarded both ways
by one thread of its own. Per direction, ``"down"`` (upstream → client: MCU → host) and ``"up"`` (client →
upstream: host → MCU), it can duplicate or drop whole chunks (what one ``recv`` returned: on this link, usually one
frame), flip bits, hold all traffic for a while (a stall: nothing is lost, it arrives late and in order), and
re-send one complete old frame from about a given age ago (a replayed STATE). The random faults are seeded, so a
run repeats as far as the chunking of the traffic does. What happens to the bytes is `service.sim.wirefaults`; the
sockets and the rounds that move the bytes are `service.sim.relay`; this module is the thread and the settings.

Unlike the simulator's own `FaultInjector` (bytes lost or changed inside the device), these are the faults of what
lies between: a USB hub re-sending a packet, a stalled driver, a bus that delivers a stale buffer.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, fields
from types import TracebackType
from typing import Self

import numpy as np

from service.sim.relay import Relay
from service.sim.wirefaults import DIRECTIONS, Line, LineCounters, LineFaults, Replayed
from service.threads import LoopThread

__all__ = ["DIRECTIONS", "FaultProxy", "LineCounters", "LineFaults", "ProxyError", "ProxyStats", "Replayed"]


class ProxyError(RuntimeError):
    """The proxy was used in the wrong order, or its thread died (the original exception is the ``__cause__``)."""


@dataclass(frozen=True, slots=True)
class ProxyStats:
    """Counters since start: connections accepted, and what was done to each direction."""

    connections: int
    down: LineCounters
    up: LineCounters


class FaultProxy:
    """A TCP relay with seeded wire faults per direction; `start()`/`stop()` or a ``with`` block.

    Every setter is thread-safe and takes effect at once, so a test changes the faults while traffic flows.

    Args:
        upstream: (host, port) each client is connected to.
        host: interface to listen on (keep it 127.0.0.1 in tests).
        port: TCP port; 0 picks a free one (read `.address` after `start`).
        seed: seeds the random faults (each direction draws from a stream of its own).
        down: faults MCU → host at start.
        up: faults host → MCU at start.
        delimiter: the byte that ends a frame (0x00 for the binary protocol, 0x0A for text mode).
        history_s: how far back `replay_old` can reach.
    """

    def __init__(
        self,
        upstream: tuple[str, int],
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        seed: int = 0,
        down: LineFaults | None = None,
        up: LineFaults | None = None,
        delimiter: int = 0x00,
        history_s: float = 10.0,
    ) -> None:
        self._bind = (host, port)
        self._lock = threading.Lock()
        self._lines = {
            "down": Line(down or LineFaults(), np.random.default_rng([seed, 0])),
            "up": Line(up or LineFaults(), np.random.default_rng([seed, 1])),
        }
        self._relay = Relay(upstream, self._lines, self._lock, delimiter=delimiter, history_s=history_s)
        self._thread = LoopThread("fault-proxy", self._run, wake=self._relay.wake)
        self._address: tuple[str, int] | None = None

    # --- lifecycle ----------------------------------------------------------------------------------------

    def start(self) -> Self:
        """Listen and start the relay's thread.

        Returns:
            self, for ``with FaultProxy(...).start() as proxy``.

        Raises:
            ProxyError: already started.
            OSError: the address cannot be bound.
        """
        if self._thread.started:
            raise ProxyError("FaultProxy already started")
        self._address = self._relay.listen(self._bind)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop and join the thread and close every socket. Idempotent.

        A thread that would not stop is warned about (`LoopThread.stop`) and keeps its sockets, which it may still
        be using; a later `stop` tries again.

        Raises:
            ProxyError: the thread had died; its exception is the ``__cause__``.
        """
        if not self._thread.started or not self._thread.stop():
            return
        self._relay.close()
        if self._thread.error is not None:
            error = self._thread.error
            raise ProxyError(f"the proxy thread died: {error!r}") from error

    def __enter__(self) -> Self:
        if not self._thread.started:
            self.start()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread.alive

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) the proxy listens on.

        Raises:
            ProxyError: before `start`.
        """
        if self._address is None:
            raise ProxyError("FaultProxy.address is only known after start()")
        return self._address

    @property
    def url(self) -> str:
        """The link URL that reaches the upstream through this proxy: ``socket://host:port``."""
        host, port = self.address
        return f"socket://{host}:{port}"

    def _run(self, ready: Callable[[], None]) -> None:
        # What it raises, LoopThread keeps for stop() to re-raise in the owner's thread.
        self._relay.run(self._thread.stopping, ready)

    # --- faults, from any thread --------------------------------------------------------------------------

    def faults(self, direction: str) -> LineFaults:
        """The faults applied to `direction` now."""
        with self._lock:
            return self._line(direction).faults

    def set_faults(self, direction: str, **changes: float) -> LineFaults:
        """Change some of `direction`'s `LineFaults` fields (``dup=0.1``, ``flip=1e-3``...).

        Returns:
            The faults now applied to `direction`.

        Raises:
            ValueError: an unknown direction or field, or a value out of range.
        """
        with self._lock:
            updated = self._line(direction).configure(**changes)
        self._relay.wake()
        return updated

    def clear_faults(self) -> None:
        """No faults in either direction from now on (a stall under way runs out)."""
        for direction in DIRECTIONS:
            self.set_faults(direction, **{f.name: 0.0 for f in fields(LineFaults)})

    def stall(self, direction: str, seconds: float) -> None:
        """Hold all traffic of `direction` for `seconds` from now; it is delivered, in order, afterwards.

        Raises:
            ValueError: an unknown direction, or a negative or infinite duration.
        """
        if not 0.0 <= seconds < float("inf"):
            raise ValueError(f"seconds must be finite and >= 0, got {seconds!r}")
        with self._lock:
            self._line(direction).stall(time.monotonic(), seconds)
        self._relay.wake()

    def replay_old(self, direction: str = "down", age_s: float = 1.0, timeout: float = 5.0) -> Replayed | None:
        """Re-send, on every connection, the complete frame that passed closest to `age_s` ago.

        The copy goes in at the next frame boundary of the stream, so it arrives whole, between two frames.

        Returns:
            The frame chosen on the first connection, or None if no connection has a frame to replay yet.

        Raises:
            ValueError: an unknown direction or a negative age.
            ProxyError: the proxy is not running, or its thread did not take the request within `timeout` s.
        """
        self._line(direction)
        if age_s < 0:
            raise ValueError(f"age_s must be >= 0, got {age_s!r}")
        if not self.running:
            raise ProxyError("FaultProxy.replay_old needs a running proxy")
        done, result = self._relay.request_replay(direction, age_s)
        if not done.wait(timeout):
            raise ProxyError(f"the proxy thread did not take the replay within {timeout} s")
        return result[0]

    def stats(self) -> ProxyStats:
        """What the proxy has done since it was made."""
        with self._lock:
            return ProxyStats(self._relay.connections, self._lines["down"].counters(), self._lines["up"].counters())

    def _line(self, direction: str) -> Line:
        try:
            return self._lines[direction]
        except KeyError:
            raise ValueError(f"direction must be one of {DIRECTIONS}, got {direction!r}") from None
