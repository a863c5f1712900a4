"""The snapshot channel: state reads from the HTTP process, answered on the control core's event loop.

GET /v1/state, /v1/pose, /healthz and /readyz read the latest snapshot, at up to hundreds of requests per second.
On the main channel each one was work for the daemon's main thread (read, unpickle the call, a task, pickle,
write), and that Python work held the GIL the control core needed to answer a STATE: under 200 GET/s the core's
response p99 was about twice what the same load of requests the daemon never sees gave (docs/performance.md).
So reads have a channel of their own, served on the control core's event loop, between its ticks, by the thread
that builds the snapshots: one SOCK_SEQPACKET message per request (its number) and per reply (the number and the
pickled snapshot). The core never waits on it: a reply that does not fit is dropped, and that request times out
in the HTTP process.

A snapshot is pickled once, by the first read that finds it new; the reads until the next tick send those bytes
again. No hello here: the channel is created with the main one, and used only once that one's hellos agreed.
"""

from __future__ import annotations

import asyncio
import logging
import pickle
import socket
import struct
from collections.abc import Callable
from typing import Protocol

from service.api.wire import Pending
from service.model import CoreUnavailable, StateSnapshot

__all__ = ["READ_TIMEOUT_S", "SnapshotReader", "SnapshotServer", "SnapshotSource"]

log = logging.getLogger(__name__)

_REQUEST = struct.Struct("!Q")
# Largest reply read; a snapshot pickles to about 1 kB. (A bigger buffer would be allocated on every read.)
_MAX_SNAPSHOT = 64 * 1024
# Requests handled per wake-up of the core's loop; the rest wait for the next, so a burst cannot hold a tick.
_REQUESTS_PER_WAKE = 16
# A read that takes longer than this means the core is wedged; the request is answered 503, not left hanging.
READ_TIMEOUT_S = 30.0


class SnapshotSource(Protocol):
    """What serves snapshots from the control core's thread (`service.controller.Controller`)."""

    def snapshot(self) -> StateSnapshot: ...

    async def run_on_core(self, fn: Callable[[], None]) -> None: ...


class SnapshotServer:
    """The daemon's end of the snapshot channel; `start` and `close` run on the control core's event loop.

    Args:
        sock: its end of a SOCK_SEQPACKET socket pair.
        snapshot: the latest snapshot; a new object each tick, the same one between ticks.
    """

    def __init__(self, sock: socket.socket, snapshot: Callable[[], StateSnapshot]) -> None:
        sock.setblocking(False)
        self._sock = sock
        self._snapshot = snapshot
        self._loop: asyncio.AbstractEventLoop | None = None
        # The last snapshot sent and its pickle. Holding the object keeps its identity from being reused.
        self._pickled_snapshot: object = None
        self._pickled = b""
        self.pickles = 0  # snapshots pickled, for the tests and for anyone wondering what the cache saves

    def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(self._sock.fileno(), self._on_readable)

    def close(self) -> None:
        if self._loop is not None and self._sock.fileno() >= 0:
            self._loop.remove_reader(self._sock.fileno())
        self._sock.close()

    def _body(self) -> bytes:
        snapshot = self._snapshot()
        if snapshot is not self._pickled_snapshot:
            self._pickled = pickle.dumps(snapshot, protocol=pickle.HIGHEST_PROTOCOL)
            self._pickled_snapshot = snapshot
            self.pickles += 1
        return self._pickled

    def _on_readable(self) -> None:
        for _ in range(_REQUESTS_PER_WAKE):
            try:
                request = self._sock.recv(_REQUEST.size)
            except BlockingIOError:
                return
            except OSError:
                self.close()
                return
            if not request:  # the HTTP process has gone; a new one gets a new channel
                self.close()
                return
            if len(request) != _REQUEST.size:
                log.error("snapshot channel: a request of %d bytes, not %d; ignored", len(request), _REQUEST.size)
                continue
            try:
                body = self._body()
            except Exception:  # never out of the core's loop; that request times out (503)
                log.exception("snapshot channel: the snapshot could not be sent")
                continue
            try:
                self._sock.sendmsg((request, body))  # one datagram, without copying the pickle into it
            except BlockingIOError:
                log.warning("snapshot channel full: a reply dropped (is the HTTP process stuck?)")
            except OSError:
                self.close()
                return


class SnapshotReader:
    """The HTTP process's end of the snapshot channel: `read` asks for the latest snapshot and waits for it."""

    def __init__(self, sock: socket.socket) -> None:
        sock.setblocking(False)
        self._sock = sock
        self._waiting = Pending()
        self._lost: CoreUnavailable | None = None
        self._loop: asyncio.AbstractEventLoop | None = None

    def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(self._sock.fileno(), self._on_readable)

    def close(self) -> None:
        self._fail(CoreUnavailable("the daemon's control process is gone"))

    async def read(self, timeout: float = READ_TIMEOUT_S) -> StateSnapshot:
        """The latest snapshot.

        Raises:
            CoreUnavailable: no answer within ``timeout`` s, the channel is full, or the daemon's end is closed.
        """
        if self._lost is not None:
            raise CoreUnavailable(str(self._lost))  # a new one: raising one instance again grows its traceback
        request_id, future = self._waiting.add()
        try:
            self._sock.send(_REQUEST.pack(request_id))
            async with asyncio.timeout(timeout):
                snapshot: StateSnapshot = await future
                return snapshot
        except TimeoutError:  # before OSError, of which it is a subclass
            raise CoreUnavailable(f"the control core did not answer read_snapshot in {timeout:g} s") from None
        except BlockingIOError:
            raise CoreUnavailable("the control core is not taking snapshot requests (channel full)") from None
        except OSError as exc:  # the send: the daemon's end is closed
            self._waiting.discard(request_id)  # first: `_fail` would fail this future, and nobody awaits it now
            self._fail(CoreUnavailable(f"the daemon's control process is gone: {exc}"))
            raise CoreUnavailable(str(self._lost)) from None
        finally:
            self._waiting.discard(request_id)

    def _on_readable(self) -> None:
        while True:
            try:
                reply = self._sock.recv(_MAX_SNAPSHOT)
            except BlockingIOError:
                return
            except OSError as exc:
                self._fail(CoreUnavailable(f"the daemon's control process is gone: {exc}"))
                return
            if not reply:
                self._fail(CoreUnavailable("the daemon's control process is gone"))
                return
            (request_id,) = _REQUEST.unpack_from(reply)
            future = self._waiting.take(request_id)
            if future is None:
                continue  # that request timed out already
            try:
                snapshot = pickle.loads(reply[_REQUEST.size:])
            except Exception as exc:  # one reply we cannot read: that request fails (503), the others go on
                future.set_exception(CoreUnavailable(f"unreadable snapshot from the daemon: {exc}"))
                continue
            future.set_result(snapshot)

    def _fail(self, why: CoreUnavailable) -> None:
        if self._lost is None:
            self._lost = why
            if self._loop is not None and self._sock.fileno() >= 0:
                self._loop.remove_reader(self._sock.fileno())
            self._sock.close()
        self._waiting.fail_all(self._lost)
