"""The serial link to the MCU: opens a link URL and turns its bytes into protocol frames and back.

URLs, as python-can chooses a backend from a string:
  - ``socket://HOST:PORT`` — TCP, through pyserial's URL handler (e.g. to ``hexapod sim --listen``);
  - a device path such as ``/dev/ttyACM0`` (or a pty path) — a real serial port at the configured baud rate;
  - ``sim://`` is resolved by the daemon to the pty of its in-process simulator before it gets here.

pyserial-asyncio-fast rather than pyserial-asyncio: it is maintained, writes straight to the fd when its buffer is
empty (no extra loop iteration between SETPOINT and the wire), and runs ``socket://`` on asyncio's own TCP transport
instead of polling a socket-backed Serial object.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import serial
import serial_asyncio_fast

from protocol import Frame, Message, codec

__all__ = ["Link", "LinkCounters", "LinkError"]

log = logging.getLogger(__name__)

SEQ_MOD = 1 << 16


class LinkError(ConnectionError):
    """The link could not be opened or was lost; the message says which URL and why."""


@dataclass
class LinkCounters:
    frames_tx: int = 0
    bytes_tx: int = 0
    bytes_rx: int = 0


class _Protocol(asyncio.Protocol):
    def __init__(self, link: Link) -> None:
        self._link = link

    def data_received(self, data: bytes) -> None:
        self._link._data_received(data)

    def connection_lost(self, exc: Exception | None) -> None:
        self._link._connection_lost(exc)


class Link:
    """One open connection to the MCU.

    `on_frame(frame, t_rx)` is called for every decoded frame with the host's `perf_counter()` at the moment its bytes
    arrived (the start of the response-latency measurement). `on_lost(exc)` is called once when the link goes away.
    """

    def __init__(
        self,
        url: str,
        *,
        baud: int,
        codec_name: str,
        on_frame: Callable[[Frame, float], None],
        on_lost: Callable[[Exception | None], None],
    ) -> None:
        self.url = url
        self.baud = baud
        self.decoder, self.encoder = codec(codec_name)
        self.counters = LinkCounters()
        self._on_frame = on_frame
        self._on_lost = on_lost
        self._transport: asyncio.BaseTransport | None = None
        self._seq = 0
        self._closed = False

    async def open(self) -> None:
        """Open the URL. Raises `LinkError` naming the URL and the cause."""
        loop = asyncio.get_running_loop()
        kwargs: dict[str, Any] = {}
        if not self.url.startswith("socket://"):
            kwargs["baudrate"] = self.baud
        try:
            transport, _ = await serial_asyncio_fast.create_serial_connection(
                loop, lambda: _Protocol(self), self.url, **kwargs
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f"cannot open {self.url}: {exc}") from exc
        self._transport = transport

    @property
    def is_open(self) -> bool:
        return self._transport is not None and not self._closed

    def send(self, message: Message) -> int:
        """Encode and write one message; returns the sequence number it went out with."""
        return self._write(*self.encode_next(message))

    def encode_next(self, message: Message) -> tuple[int, bytes]:
        """(sequence number, bytes) that `send(message)` would write now, for `send_encoded` later.

        The control loop encodes the next tick's SETPOINT while the MCU is between ticks, so that answering a
        STATE is a write alone.
        """
        return self._seq, self.encoder.encode(message, self._seq)

    def send_encoded(self, encoded: tuple[int, bytes], message: Message) -> int:
        """Write bytes from `encode_next`; if another frame went out since, encode `message` afresh."""
        seq, data = encoded
        if seq != self._seq:
            return self.send(message)
        return self._write(seq, data)

    def _write(self, seq: int, data: bytes) -> int:
        transport = self._transport
        if transport is None or self._closed:
            raise LinkError(f"{self.url}: link is not open")
        self._seq = (seq + 1) % SEQ_MOD
        transport.write(data)  # type: ignore[attr-defined]
        self.counters.frames_tx += 1
        self.counters.bytes_tx += len(data)
        return seq

    def close(self) -> None:
        if self._transport is not None and not self._closed:
            self._closed = True
            self._transport.close()

    def _data_received(self, data: bytes) -> None:
        t_rx = time.perf_counter()
        self.counters.bytes_rx += len(data)
        self.decoder.feed(data)
        for frame in self.decoder:
            try:
                self._on_frame(frame, t_rx)
            except Exception:
                # A bug in frame handling must not take the link (and the robot) down with it.
                log.exception("error while handling %s from %s", type(frame.message).__name__, self.url)

    def _connection_lost(self, exc: Exception | None) -> None:
        self._closed = True
        self._on_lost(exc)
