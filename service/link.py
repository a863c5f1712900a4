"""The serial link to the MCU as a byte pipe: opens a link URL, writes bytes, hands over the bytes that arrive.

What the bytes mean is `protocol.HostSession`'s business (sans-IO): the link knows nothing of frames.

URLs, as python-can chooses a backend from a string:
  - ``socket://HOST:PORT`` — TCP, on the event loop's own TCP transport (e.g. to ``hexapod sim --listen``);
  - a device path such as ``/dev/ttyACM0`` (or a pty path) — a real serial port at the configured baud rate;
  - ``sim://`` is resolved by the daemon to the pty of its in-process simulator before it gets here.

pyserial-asyncio-fast rather than pyserial-asyncio for devices: it is maintained and writes straight to the fd when
its buffer is empty (no extra loop iteration between SETPOINT and the wire). ``socket://`` is opened here with
`loop.create_connection`, not through it: its way of dressing the TCP transport up as a serial one (setting
attributes on it) fails on uvloop's transport, and the link needs nothing of pyserial for TCP.
"""

from __future__ import annotations

import array
import asyncio
import fcntl
import logging
import termios
import time
import urllib.parse
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import serial
import serial_asyncio_fast

__all__ = ["Link", "LinkCounters", "LinkError"]

log = logging.getLogger(__name__)


class LinkError(ConnectionError):
    """The link could not be opened or was lost; the message says which URL and why."""


@dataclass
class LinkCounters:
    bytes_tx: int = 0
    bytes_rx: int = 0
    writes: int = 0


def _tcp_address(url: str) -> tuple[str, int]:
    """HOST and PORT of ``socket://HOST:PORT``; ValueError naming what is missing."""
    parsed = urllib.parse.urlsplit(url)
    if not parsed.hostname or parsed.port is None:  # .port raises ValueError itself for a bad number
        raise ValueError("expected socket://HOST:PORT")
    return parsed.hostname, parsed.port


class _Protocol(asyncio.Protocol):
    def __init__(self, link: Link) -> None:
        self._link = link

    def data_received(self, data: bytes) -> None:
        self._link._data_received(data)

    def connection_lost(self, exc: Exception | None) -> None:
        self._link._connection_lost(exc)


class Link:
    """One open connection to the MCU.

    `on_data(data, t_rx)` is called with every chunk that arrives and the host's `perf_counter()` at that moment
    (the start of the response-latency measurement). `on_lost(exc)` is called once when the link goes away.
    """

    def __init__(
        self,
        url: str,
        *,
        baud: int,
        on_data: Callable[[bytes, float], None],
        on_lost: Callable[[Exception | None], None],
    ) -> None:
        self.url = url
        self.baud = baud
        self.counters = LinkCounters()
        self._on_data = on_data
        self._on_lost = on_lost
        self._transport: asyncio.BaseTransport | None = None
        self._fd = -1
        self._closed = False
        self._resume: asyncio.TimerHandle | None = None  # while reading is paused (`pause_until`)
        self._gone: asyncio.Future[None] | None = None  # done once the transport has really let go of the port

    async def open(self) -> None:
        """Open the URL. Raises `LinkError` naming the URL and the cause."""
        loop = asyncio.get_running_loop()
        transport: asyncio.BaseTransport
        try:
            if self.url.startswith("socket://"):
                host, port = _tcp_address(self.url)
                transport, _ = await loop.create_connection(lambda: _Protocol(self), host, port)
            else:
                transport, _ = await serial_asyncio_fast.create_serial_connection(
                    loop, lambda: _Protocol(self), self.url, baudrate=self.baud
                )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f"cannot open {self.url}: {exc}") from exc
        self._transport = transport
        self._gone = loop.create_future()
        # socket:// runs on the loop's TCP transport, a device on serial_asyncio_fast's: either has one fd.
        holder: Any = transport.get_extra_info("socket") or getattr(transport, "serial", None)
        try:
            self._fd = int(holder.fileno()) if holder is not None else -1
        except (OSError, AttributeError, ValueError):
            self._fd = -1

    @property
    def is_open(self) -> bool:
        return self._transport is not None and not self._closed

    def write(self, data: bytes) -> None:
        """Write bytes now (the transport writes straight to the fd when its buffer is empty)."""
        transport = self._transport
        if transport is None or self._closed:
            raise LinkError(f"{self.url}: link is not open")
        transport.write(data)  # type: ignore[attr-defined]
        self.counters.writes += 1
        self.counters.bytes_tx += len(data)

    def pause_until(self, when: float) -> None:
        """Stop reading until the loop's clock reaches `when` (or `resume`): what arrives meanwhile waits in the
        OS's buffer and comes in one chunk. The control core's way of not waking for every STATE while nothing
        moves (`service.core.pacing`)."""
        transport = self._transport
        if transport is None or self._closed:
            return
        if not self._cancel_resume():
            transport.pause_reading()  # type: ignore[attr-defined]
        self._resume = asyncio.get_running_loop().call_at(when, self.resume)

    def resume(self) -> None:
        """Read again now, if reading was paused."""
        if self._cancel_resume() and self._transport is not None and not self._closed:
            self._transport.resume_reading()  # type: ignore[attr-defined]

    def _cancel_resume(self) -> bool:
        """Cancel the paused reading's timer; whether reading was paused."""
        timer, self._resume = self._resume, None
        if timer is None:
            return False
        timer.cancel()
        return True

    def unread(self) -> int:
        """Bytes the OS holds for us that have not been read yet (FIONREAD); 0 when that cannot be known.

        The stale-MCU check asks this before it calls the MCU silent: after a host stall its STATE frames may be
        waiting right here.
        """
        if self._fd < 0 or self._closed:
            return 0
        buf = array.array("i", [0])
        try:
            fcntl.ioctl(self._fd, termios.FIONREAD, buf, True)
        except OSError:
            return 0
        return int(buf[0])

    def close(self) -> None:
        """Stop writing and start closing; the port is released a moment later (`wait_closed`)."""
        self._cancel_resume()
        if self._transport is not None and not self._closed:
            self._closed = True
            self._transport.close()

    async def wait_closed(self, timeout: float = 2.0) -> None:
        """Close, and return once the port is released: serial_asyncio_fast closes it in a task of its own,
        through the executor, and a link reopened before that would find the device busy."""
        self.close()
        if self._gone is not None and not self._gone.done():
            try:
                await asyncio.wait_for(asyncio.shield(self._gone), timeout)
            except TimeoutError:
                log.warning("%s: the port did not close within %.1f s", self.url, timeout)

    def _data_received(self, data: bytes) -> None:
        t_rx = time.perf_counter()
        self.counters.bytes_rx += len(data)
        try:
            self._on_data(data, t_rx)
        except Exception:
            # A bug in frame handling must not take the link (and the robot) down with it.
            log.exception("error while handling %d bytes from %s", len(data), self.url)

    def _connection_lost(self, exc: Exception | None) -> None:
        self._cancel_resume()
        self._closed = True
        if self._gone is not None and not self._gone.done():
            self._gone.set_result(None)
        self._on_lost(exc)
