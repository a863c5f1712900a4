"""The snapshot channel: state reads from the HTTP process, answered on the control core's event loop.

GET /v1/state, /v1/pose, /healthz and /readyz read the latest snapshot, at up to hundreds of requests per second.
On the main channel each one was work for the daemon's main thread (read, unpickle the call, a task, pickle,
write), and that Python work held the GIL the control core needed to answer a STATE: under 200 GET/s the core's
response p99 was about twice what the same load of requests the daemon never sees gave (docs/performance.md).
So reads have a channel of their own, served on the control core's event loop, between its ticks, by the thread
that builds the snapshots: one SOCK_SEQPACKET message per request (its number) and per reply (the number and the
encoded state). The core never waits on it: a reply that does not fit is dropped, and that request times out
in the HTTP process.

What a reply carries is the state as GET /v1/state returns it, plain data (`service.api.local.encode_state`), not
the snapshot: the HTTP process reads its fields and never unpickles a `kinematics.Pose`, so it never imports
numpy. It is pickled (`encode_plain`): a plain dict pickles in about 4 µs on the core's thread, where JSON takes
30; by a pickler that refuses anything but plain data, and read back by an unpickler that loads no class at all
(`decode_plain`), so that a numpy number slipped into the state can never load numpy here. A snapshot is encoded
once, by the first read that finds it new; the reads until the next tick send those bytes again. No hello here:
the channel is created with the main one, and used only once that one's hellos agreed.
"""

from __future__ import annotations

import asyncio
import io
import logging
import pickle
import socket
import struct
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Generic, Protocol, TypeVar

from service.api.contract import State, Unavailable
from service.api.wire import Pending

if TYPE_CHECKING:
    from service.model import StateSnapshot

__all__ = ["READ_TIMEOUT_S", "SnapshotReader", "SnapshotServer", "SnapshotSource", "decode_plain", "encode_plain"]

log = logging.getLogger(__name__)

_REQUEST = struct.Struct("!Q")
# Largest reply read; a state encodes to about 1.5 kB. (A bigger buffer would be allocated on every read.)
_MAX_SNAPSHOT = 64 * 1024
# Requests handled per wake-up of the core's loop; the rest wait for the next, so a burst cannot hold a tick.
_REQUESTS_PER_WAKE = 16
# A read that takes longer than this means the core is wedged; the request is answered 503, not left hanging.
READ_TIMEOUT_S = 30.0


class _PlainPickler(pickle.Pickler):
    # The C pickler asks this of every object but the exact builtin types (None, bool, int, float, str, bytes,
    # list, tuple, dict, set): plain data pickles at full speed, and anything else is refused, a numpy float too.
    def reducer_override(self, obj: Any) -> Any:
        raise TypeError(f"a {type(obj).__module__}.{type(obj).__qualname__} is no plain data")


def encode_plain(value: Any) -> bytes:
    """``value`` as a reply carries it.

    Args:
        value: plain data: dicts, lists, tuples, strings, numbers, None; of those exact types, not subclasses.

    Raises:
        TypeError: ``value`` holds anything else, which `decode_plain` would refuse.
    """
    buffer = io.BytesIO()
    _PlainPickler(buffer, protocol=pickle.HIGHEST_PROTOCOL).dump(value)
    return buffer.getvalue()


class _PlainUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        raise pickle.UnpicklingError(f"{module}.{name} in the state: the channel carries plain data only")


def decode_plain(body: bytes) -> Any:
    """What `encode_plain` encoded.

    Raises:
        pickle.UnpicklingError: ``body`` holds an object of some class (a numpy number: a bug in the daemon),
            which is not loaded; or is no pickle.
    """
    return _PlainUnpickler(io.BytesIO(body)).load()


class SnapshotSource(Protocol):
    """What serves snapshots from the control core's thread (`service.controller.Controller`)."""

    def snapshot(self) -> StateSnapshot: ...

    async def run_on_core(self, fn: Callable[[], None]) -> None: ...


_S = TypeVar("_S")


class SnapshotServer(Generic[_S]):
    """The daemon's end of the snapshot channel; `start` and `close` run on the control core's event loop.

    Args:
        sock: its end of a SOCK_SEQPACKET socket pair.
        snapshot: the latest snapshot; a new object each tick, the same one between ticks.
        encode: a snapshot as a reply carries it (`service.api.local.encode_state`).
    """

    def __init__(self, sock: socket.socket, snapshot: Callable[[], _S], encode: Callable[[_S], bytes]) -> None:
        sock.setblocking(False)
        self._sock = sock
        self._snapshot = snapshot
        self._encode = encode
        self._loop: asyncio.AbstractEventLoop | None = None
        # The last snapshot sent and its encoding. Holding the object keeps its identity from being reused.
        self._encoded_snapshot: object = None
        self._encoded = b""
        self.encodes = 0  # snapshots encoded, for the tests and for anyone wondering what the cache saves

    def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(self._sock.fileno(), self._on_readable)

    def close(self) -> None:
        if self._loop is not None and self._sock.fileno() >= 0:
            self._loop.remove_reader(self._sock.fileno())
        self._sock.close()

    def _body(self) -> bytes:
        snapshot = self._snapshot()
        if snapshot is not self._encoded_snapshot:
            self._encoded = self._encode(snapshot)
            self._encoded_snapshot = snapshot
            self.encodes += 1
        return self._encoded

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
                self._sock.sendmsg((request, body))  # one datagram, without copying the body into it
            except BlockingIOError:
                log.warning("snapshot channel full: a reply dropped (is the HTTP process stuck?)")
            except OSError:
                self.close()
                return


class SnapshotReader:
    """The HTTP process's end of the snapshot channel: `read` asks for the latest state and waits for it."""

    def __init__(self, sock: socket.socket) -> None:
        sock.setblocking(False)
        self._sock = sock
        self._waiting = Pending()
        self._lost: Unavailable | None = None
        self._loop: asyncio.AbstractEventLoop | None = None

    def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(self._sock.fileno(), self._on_readable)

    def close(self) -> None:
        self._fail(Unavailable("the daemon's control process is gone"))

    async def read(self, timeout: float = READ_TIMEOUT_S) -> State:
        """The state of the latest snapshot, as GET /v1/state returns it.

        Raises:
            Unavailable: no answer within ``timeout`` s, the channel is full, or the daemon's end is closed.
        """
        if self._lost is not None:
            raise Unavailable(str(self._lost))  # a new one: raising one instance again grows its traceback
        request_id, future = self._waiting.add()
        try:
            self._sock.send(_REQUEST.pack(request_id))
            async with asyncio.timeout(timeout):
                state: State = await future
                return state
        except TimeoutError:  # before OSError, of which it is a subclass
            raise Unavailable(f"the control core did not answer read_state in {timeout:g} s") from None
        except BlockingIOError:
            raise Unavailable("the control core is not taking snapshot requests (channel full)") from None
        except OSError as exc:  # the send: the daemon's end is closed
            self._waiting.discard(request_id)  # first: `_fail` would fail this future, and nobody awaits it now
            self._fail(Unavailable(f"the daemon's control process is gone: {exc}"))
            raise Unavailable(str(self._lost)) from None
        finally:
            self._waiting.discard(request_id)

    def _on_readable(self) -> None:
        while True:
            try:
                reply = self._sock.recv(_MAX_SNAPSHOT)
            except BlockingIOError:
                return
            except OSError as exc:
                self._fail(Unavailable(f"the daemon's control process is gone: {exc}"))
                return
            if not reply:
                self._fail(Unavailable("the daemon's control process is gone"))
                return
            (request_id,) = _REQUEST.unpack_from(reply)
            future = self._waiting.take(request_id)
            if future is None:
                continue  # that request timed out already
            try:
                state = decode_plain(reply[_REQUEST.size:])
                if not isinstance(state, dict):
                    raise ValueError(f"a {type(state).__name__}, not a state")
            except Exception as exc:  # one reply we cannot read: that request fails (503), the others go on
                log.error("snapshot channel: unreadable state from the daemon: %s", exc)
                future.set_exception(Unavailable(f"unreadable state from the daemon: {exc}"))
                continue
            future.set_result(state)

    def _fail(self, why: Unavailable) -> None:
        if self._lost is None:
            self._lost = why
            if self._loop is not None and self._sock.fileno() >= 0:
                self._loop.remove_reader(self._sock.fileno())
            self._sock.close()
        self._waiting.fail_all(self._lost)
