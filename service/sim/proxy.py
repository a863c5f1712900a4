"""`FaultProxy`: a TCP relay that breaks the wire on purpose, between a host's ``socket://`` link and the simulator.

Each accepted client is connected to the upstream (``hexapod sim --listen``) and the bytes are forwarded both ways
by one thread of its own. Per direction, ``"down"`` (upstream → client: MCU → host) and ``"up"`` (client →
upstream: host → MCU), it can duplicate or drop whole chunks (what one ``recv`` returned: on this link, usually one
frame), flip bits, hold all traffic for a while (a stall: nothing is lost, it arrives late and in order), and
re-send one complete old frame from about a given age ago (a replayed STATE). The random faults are seeded, so a
run repeats as far as the chunking of the traffic does. What happens to the bytes is `service.sim.wirefaults`.

Unlike the simulator's own `FaultInjector` (bytes lost or changed inside the device), these are the faults of what
lies between: a USB hub re-sending a packet, a stalled driver, a bus that delivers a stale buffer.
"""

from __future__ import annotations

import contextlib
import selectors
import socket
import threading
import time
from dataclasses import dataclass, fields
from types import TracebackType
from typing import Self

import numpy as np

from service.sim.wirefaults import DIRECTIONS, Line, LineCounters, LineFaults, Replayed, Stream

__all__ = ["DIRECTIONS", "FaultProxy", "LineCounters", "LineFaults", "ProxyError", "ProxyStats", "Replayed"]

_READ_SIZE = 65536
# Bytes held for one direction of one connection before the proxy stops reading its source: back-pressure, so a
# long stall or a destination that does not read costs bounded memory.
_BUFFER_LIMIT = 1 << 20
_IDLE_WAIT_S = 0.5
_CONNECT_TIMEOUT_S = 2.0


class ProxyError(RuntimeError):
    """The proxy was used in the wrong order, or its thread died (the original exception is the ``__cause__``)."""


@dataclass(frozen=True, slots=True)
class ProxyStats:
    """Counters since start: connections accepted, and what was done to each direction."""

    connections: int
    down: LineCounters
    up: LineCounters


@dataclass
class _Pipe:
    src: socket.socket
    dst: socket.socket
    stream: Stream


@dataclass
class _Pair:
    client: socket.socket
    upstream: socket.socket
    pipes: dict[str, _Pipe]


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
        self._upstream = upstream
        self._bind = (host, port)
        self._delimiter = delimiter
        self._history_s = history_s
        self._lock = threading.Lock()
        self._lines = {
            "down": Line(down or LineFaults(), np.random.default_rng([seed, 0])),
            "up": Line(up or LineFaults(), np.random.default_rng([seed, 1])),
        }
        self._replays: list[tuple[str, float, threading.Event, list[Replayed | None]]] = []
        self._pairs: list[_Pair] = []
        self._dead: list[socket.socket] = []  # sockets of ended connections, for the thread to unregister and close
        self._connections = 0
        self._listener: socket.socket | None = None
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self._error: BaseException | None = None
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
        if self._thread is not None:
            raise ProxyError("FaultProxy already started")
        listener = socket.create_server(self._bind)
        listener.setblocking(False)
        self._listener = listener
        host, port = listener.getsockname()[:2]
        self._address = (str(host), int(port))
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._stopping.clear()
        self._thread = threading.Thread(target=self._run, name="fault-proxy", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop and join the thread and close every socket. Idempotent.

        Raises:
            ProxyError: the thread had died; its exception is the ``__cause__``.
        """
        thread, self._thread = self._thread, None
        if thread is None:
            return
        self._stopping.set()
        self._wake()
        thread.join()
        for pair in self._pairs:
            self._dead += [pair.client, pair.upstream]
        self._pairs.clear()
        for sock in [*self._dead, self._listener, self._wake_r, self._wake_w]:
            if sock is not None:
                sock.close()
        self._dead.clear()
        self._listener = self._wake_r = self._wake_w = None
        if self._error is not None:
            raise ProxyError(f"the proxy thread died: {self._error!r}") from self._error

    def __enter__(self) -> Self:
        if self._thread is None:
            self.start()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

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
        self._wake()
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
        self._wake()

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
        done = threading.Event()
        result: list[Replayed | None] = []
        with self._lock:
            self._replays.append((direction, age_s, done, result))
        self._wake()
        if not done.wait(timeout):
            raise ProxyError(f"the proxy thread did not take the replay within {timeout} s")
        return result[0]

    def stats(self) -> ProxyStats:
        """What the proxy has done since it was made."""
        with self._lock:
            return ProxyStats(self._connections, self._lines["down"].counters(), self._lines["up"].counters())

    def _line(self, direction: str) -> Line:
        try:
            return self._lines[direction]
        except KeyError:
            raise ValueError(f"direction must be one of {DIRECTIONS}, got {direction!r}") from None

    def _wake(self) -> None:
        if self._wake_w is not None:
            with contextlib.suppress(OSError):
                self._wake_w.send(b"x")

    # --- the relay thread ---------------------------------------------------------------------------------

    def _run(self) -> None:
        try:
            with selectors.DefaultSelector() as sel:
                self._loop(sel)
        except BaseException as exc:  # kept for stop() to re-raise in the owner's thread
            self._error = exc

    def _loop(self, sel: selectors.BaseSelector) -> None:
        assert self._listener is not None and self._wake_r is not None
        sel.register(self._listener, selectors.EVENT_READ)
        sel.register(self._wake_r, selectors.EVENT_READ)
        masks: dict[socket.socket, int] = {}
        while not self._stopping.is_set():
            with self._lock:
                now = time.monotonic()
                timeout = self._stalls_and_timeout(now)
                wanted = self._masks(now)
            for sock in set(masks) | set(wanted):
                mask = wanted.get(sock, 0)
                if mask == masks.get(sock, 0):
                    continue
                if not mask:
                    sel.unregister(sock)
                elif sock in masks:
                    sel.modify(sock, mask)
                else:
                    sel.register(sock, mask)
            masks = {s: m for s, m in wanted.items() if m}
            for key, events in sel.select(timeout):
                ready = key.fileobj
                if ready is self._wake_r:
                    with contextlib.suppress(BlockingIOError):
                        self._wake_r.recv(4096)
                elif ready is self._listener:
                    self._accept()
                else:
                    assert isinstance(ready, socket.socket)
                    self._service(ready, events)
            with self._lock:
                self._take_replays(time.monotonic())
                dead, self._dead = self._dead, []
            for sock in dead:
                if masks.pop(sock, 0):
                    sel.unregister(sock)
                sock.close()

    def _stalls_and_timeout(self, now: float) -> float:
        """Start the periodic stalls that fell due; return how long select() may sleep.

        That is until the next periodic stall, or the end of a stall that holds data back.
        """
        wake = now + _IDLE_WAIT_S
        for direction, line in self._lines.items():
            next_stall = line.tick(now)
            if next_stall is not None:
                wake = min(wake, next_stall)
            if line.held(now) and any(pair.pipes[direction].stream.out for pair in self._pairs):
                wake = min(wake, line.hold_until)
        return max(0.0, wake - now)

    def _masks(self, now: float) -> dict[socket.socket, int]:
        wanted: dict[socket.socket, int] = {}
        for pair in self._pairs:
            for direction, pipe in pair.pipes.items():
                if len(pipe.stream.out) < _BUFFER_LIMIT:
                    wanted[pipe.src] = wanted.get(pipe.src, 0) | selectors.EVENT_READ
                if pipe.stream.out and not self._lines[direction].held(now):
                    wanted[pipe.dst] = wanted.get(pipe.dst, 0) | selectors.EVENT_WRITE
        return wanted

    def _accept(self) -> None:
        assert self._listener is not None
        try:
            client, _ = self._listener.accept()
        except BlockingIOError:
            return
        try:
            # Blocking, but short: the upstream is a local simulator that accepts or refuses at once.
            upstream = socket.create_connection(self._upstream, timeout=_CONNECT_TIMEOUT_S)
        except OSError:
            client.close()  # the host sees its connection end, as with nothing listening
            return
        for s in (client, upstream):
            s.setblocking(False)
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        pipes = {
            "down": _Pipe(upstream, client, Stream(self._delimiter, self._history_s)),
            "up": _Pipe(client, upstream, Stream(self._delimiter, self._history_s)),
        }
        with self._lock:
            self._pairs.append(_Pair(client, upstream, pipes))
            self._connections += 1

    def _service(self, sock: socket.socket, events: int) -> None:
        with self._lock:
            pair = next((p for p in self._pairs if sock in (p.client, p.upstream)), None)
            if pair is None:  # its connection ended earlier in this round
                return
            if events & selectors.EVENT_READ:
                direction = "down" if sock is pair.upstream else "up"
                try:
                    data = sock.recv(_READ_SIZE)
                except BlockingIOError:
                    data = None
                except OSError:
                    data = b""
                if data == b"":
                    self._close(pair)
                    return
                if data:
                    pair.pipes[direction].stream.take(self._lines[direction], data, time.monotonic())
            if events & selectors.EVENT_WRITE:
                direction = "down" if sock is pair.client else "up"
                if not self._write(pair.pipes[direction]):
                    self._close(pair)

    def _close(self, pair: _Pair) -> None:
        """One end hung up or failed: deliver what is not held, then end both (as a cable pulled out)."""
        now = time.monotonic()
        for direction, pipe in pair.pipes.items():
            if pipe.stream.out and not self._lines[direction].held(now):
                self._write(pipe)
        self._pairs.remove(pair)
        self._dead += [pair.client, pair.upstream]

    @staticmethod
    def _write(pipe: _Pipe) -> bool:
        """Write what `pipe` holds, as far as the socket takes it; False if the destination is gone."""
        try:
            sent = pipe.dst.send(pipe.stream.out)
        except BlockingIOError:
            return True
        except OSError:
            return False
        del pipe.stream.out[:sent]
        return True

    def _take_replays(self, now: float) -> None:
        for direction, age_s, done, result in self._replays:
            chosen: Replayed | None = None
            for pair in self._pairs:
                replayed = pair.pipes[direction].stream.replay(self._lines[direction], age_s, now)
                chosen = chosen or replayed
            result.append(chosen)
            done.set()
        self._replays.clear()
