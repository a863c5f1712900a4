"""A TCP relay between `hexapod serve` and the simulated STM32 that decodes every frame the host sends: what a test
reads to tell which frames went out, and when (tests/deploy/test_serve_stop.py).
"""

from __future__ import annotations

import contextlib
import selectors
import socket
import threading
import time

from protocol import Decoder


class WireTap:
    """A TCP relay between the daemon and the simulator that decodes every frame the host sends.

    `frames` holds (monotonic time, connection number, message type name) in arrival order; `closed` the
    monotonic time each host connection ended.
    """

    def __init__(self, target: tuple[str, int]) -> None:
        self._target = target
        self._listener = socket.create_server(("127.0.0.1", 0))
        self.url = f"socket://127.0.0.1:{self._listener.getsockname()[1]}"
        self._wake_r, self._wake_w = socket.socketpair()
        self._lock = threading.Lock()
        self.frames: list[tuple[float, int, str]] = []
        self.closed: dict[int, float] = {}
        self._thread = threading.Thread(target=self._run, name="wire-tap", daemon=True)
        self._thread.start()

    def types(self, after: float = 0.0) -> list[str]:
        with self._lock:
            return [name for t, _, name in self.frames if t >= after]

    def stop(self) -> None:
        self._wake_w.send(b"x")
        self._thread.join(timeout=5)
        for s in (self._listener, self._wake_r, self._wake_w):
            s.close()

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self._listener, selectors.EVENT_READ, None)
        sel.register(self._wake_r, selectors.EVENT_READ, None)
        open_socks: list[socket.socket] = []
        connections = 0
        try:
            while True:
                for key, _ in sel.select():
                    if key.fileobj is self._wake_r:
                        return
                    if key.fileobj is self._listener:
                        host, _ = self._listener.accept()
                        mcu = socket.create_connection(self._target)
                        connections += 1
                        decoder = Decoder()
                        sel.register(host, selectors.EVENT_READ, (connections, host, mcu, decoder))
                        sel.register(mcu, selectors.EVENT_READ, (connections, mcu, host, None))
                        open_socks += [host, mcu]
                        continue
                    number, src, dst, decoder = key.data
                    if src.fileno() == -1:  # both ends were readable at once, and the other event closed this pair
                        continue
                    try:
                        data = src.recv(65536)
                    except OSError:
                        data = b""
                    if not data:
                        now = time.monotonic()
                        with self._lock:
                            self.closed.setdefault(number, now)
                        for s in (src, dst):
                            sel.unregister(s)
                            s.close()
                        continue
                    with contextlib.suppress(OSError):
                        dst.sendall(data)
                    if decoder is not None:
                        decoder.feed(data)
                        now = time.monotonic()
                        with self._lock:
                            self.frames += [(now, number, type(f.message).__name__) for f in decoder]
        finally:
            for s in open_socks:
                s.close()
            sel.close()
