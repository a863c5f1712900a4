"""The fault proxy's sockets: the listener, a pair of connections per client, and the rounds that move bytes.

`Relay` is the socket plumbing of `service.sim.proxy.FaultProxy`, which owns the thread, the settings and the public
face. Each round waits in a selector for the sockets that can move bytes now (a source while its stream has room, a
destination while it has bytes its direction does not hold back), reads what arrived into the direction's `Stream`
through its `Line` (`service.sim.wirefaults`: what happens to the bytes) and writes out what may go. The lines are
shared with the proxy's setters, so everything that touches them or the streams runs under the proxy's lock.
"""

from __future__ import annotations

import contextlib
import selectors
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from service.sim.wirefaults import Line, Replayed, Stream

__all__ = ["Relay"]

_READ_SIZE = 65536
# Bytes held for one direction of one connection before the proxy stops reading its source: back-pressure, so a
# long stall or a destination that does not read costs bounded memory.
_BUFFER_LIMIT = 1 << 20
_IDLE_WAIT_S = 0.5
_CONNECT_TIMEOUT_S = 2.0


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


@dataclass
class _ReplayRequest:
    direction: str
    age_s: float
    done: threading.Event
    result: list[Replayed | None]


class Relay:
    """The sockets of one proxy and the relay loop over them; `run` on the relay's thread, the rest from any.

    Args:
        upstream: (host, port) each client is connected to.
        lines: the two directions' faults, shared with the proxy (read and changed under `lock`).
        lock: the proxy's lock.
        delimiter: the byte that ends a frame, for the streams' replays.
        history_s: how far back a replay can reach.
    """

    def __init__(
        self, upstream: tuple[str, int], lines: dict[str, Line], lock: threading.Lock, *, delimiter: int,
        history_s: float,
    ) -> None:
        self._upstream = upstream
        self._lines = lines
        self._lock = lock
        self._delimiter = delimiter
        self._history_s = history_s
        self.connections = 0  # accepted since the relay was made; read under the lock
        self._replays: list[_ReplayRequest] = []
        self._pairs: list[_Pair] = []
        self._dead: list[socket.socket] = []  # sockets of ended connections, for the thread to unregister and close
        self._listener: socket.socket | None = None
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None

    def listen(self, bind: tuple[str, int]) -> tuple[str, int]:
        """Bind the listener (in the caller's thread, so a bad address raises there) and the wake-up pair.

        Returns:
            The (host, port) bound.

        Raises:
            OSError: the address cannot be bound.
        """
        listener = socket.create_server(bind)
        listener.setblocking(False)
        self._listener = listener
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        host, port = listener.getsockname()[:2]
        return str(host), int(port)

    def close(self) -> None:
        """Close every socket, connections included (each end sees its peer hang up). Only once `run` returned."""
        for pair in self._pairs:
            self._dead += [pair.client, pair.upstream]
        self._pairs.clear()
        for sock in [*self._dead, self._listener, self._wake_r, self._wake_w]:
            if sock is not None:
                sock.close()
        self._dead.clear()
        self._listener = self._wake_r = self._wake_w = None

    def wake(self) -> None:
        """Get the relay out of its wait, to apply a change or to see that it is to stop."""
        if self._wake_w is not None:
            with contextlib.suppress(OSError):
                self._wake_w.send(b"x")

    def request_replay(self, direction: str, age_s: float) -> tuple[threading.Event, list[Replayed | None]]:
        """Have the relay thread replay on every connection at its next round, and wake it for that.

        Returns:
            The event set once it is done, and the list that then holds the frame chosen (or None).
        """
        request = _ReplayRequest(direction, age_s, threading.Event(), [])
        with self._lock:
            self._replays.append(request)
        self.wake()
        return request.done, request.result

    # --- on the relay thread ------------------------------------------------------------------------------

    def run(self, stopping: threading.Event, ready: Callable[[], None]) -> None:
        """Relay until `stopping` is set (checked after each wake-up); `ready` once the listener is watched."""
        assert self._listener is not None and self._wake_r is not None
        with selectors.DefaultSelector() as sel:
            sel.register(self._listener, selectors.EVENT_READ)
            sel.register(self._wake_r, selectors.EVENT_READ)
            ready()
            masks: dict[socket.socket, int] = {}
            while not stopping.is_set():
                masks = self._round(sel, masks)

    def _round(self, sel: selectors.BaseSelector, masks: dict[socket.socket, int]) -> dict[socket.socket, int]:
        """One wait and what it found; returns the sockets now registered, with their masks."""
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
        return masks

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
            self.connections += 1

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
        for request in self._replays:
            chosen: Replayed | None = None
            for pair in self._pairs:
                replayed = pair.pipes[request.direction].stream.replay(self._lines[request.direction], request.age_s,
                                                                       now)
                chosen = chosen or replayed
            request.result.append(chosen)
            request.done.set()
        self._replays.clear()
