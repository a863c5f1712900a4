"""The link supervisor: connect, handshake, run until the link is lost, back off, connect again.

The handshake is `protocol.HostSession`'s (HELLO → reply → CONFIG → first STATE); this waits for its events with
timeouts and turns every way it can fail into a logged reason and a retry with backoff (`service.reconnect`).
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any, TypeVar

from protocol import (
    ClearFault,
    Disable,
    FaultCode,
    HandshakeFailed,
    HostSession,
    ProtocolError,
    SessionEvent,
    StateReceived,
    Synced,
)
from service.core.core import ControlCore
from service.link import Link, LinkError
from service.reconnect import Backoff

__all__ = ["HandshakeError", "LinkSupervisor"]

log = logging.getLogger("service.controller")

E = TypeVar("E")


class HandshakeError(ConnectionError):
    """The MCU did not answer HELLO/CONFIG as the protocol says."""


class LinkSupervisor:
    def __init__(self, core: ControlCore) -> None:
        self.core = core
        self.closing = False
        self._connected_once = False

    async def run(self) -> None:
        core, settings = self.core, self.core.settings
        backoff = Backoff(settings.reconnect_min, settings.reconnect_max)
        while not self.closing:
            try:
                await self._connect_once(backoff)
            except asyncio.CancelledError:
                await self._drop("closing")
                raise
            except (LinkError, HandshakeError, ProtocolError, OSError) as exc:
                log.warning("link %s: %s", core.url, exc)
            except Exception:
                log.exception("link %s: unexpected error", core.url)
            await self._drop("link lost")
            if self.closing:
                break
            await asyncio.sleep(backoff.next_delay())

    async def _drop(self, reason: str) -> None:
        link = self.core.link
        self.core.link_down(reason)
        if link is not None:
            await link.wait_closed()

    async def _connect_once(self, backoff: Backoff) -> None:
        core, settings = self.core, self.core.settings
        loop = asyncio.get_running_loop()
        lost: asyncio.Future[Exception | None] = loop.create_future()
        core.liveness.lost_future = lost
        link = Link(core.url, baud=settings.baud, on_data=core.on_data, on_lost=core.liveness.lost)
        await link.open()
        session = HostSession(settings.codec, channels=6)
        core.link, core.session = link, session
        link.write(session.hello())
        synced = await self._expect(lost, Synced, "HELLO reply")
        link.write(session.configure(settings.rate_hz, settings.watchdog_ms))
        # Whatever the MCU was doing before we came, the drives are off until someone enables them.
        link.write(session.send(Disable()))
        first = await self._expect(lost, StateReceived, "first STATE")
        state = first.state
        clear = state.watchdog_tripped and state.fault in (FaultCode.WATCHDOG, FaultCode.NONE)
        if clear:
            # Latched by our own absence while the link was down: that loss is already reported as such.
            log.warning("clearing the watchdog fault the MCU latched while the link was down")
            link.write(session.send(ClearFault()))
        backoff.reset()
        if self._connected_once:
            core.reconnects += 1
        self._connected_once = True
        core.connected(".".join(map(str, synced.reply.firmware)), clear)
        core.liveness.start(lost)
        exc = await lost
        raise LinkError(f"{core.url}: {exc}" if exc is not None else f"{core.url}: link closed")

    async def _expect(self, lost: asyncio.Future[Exception | None], kind: type[E], what: str) -> E:
        core = self.core
        timeout = core.settings.handshake_timeout
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while True:
            waiter: asyncio.Future[SessionEvent] = loop.create_future()
            core.supervisor_waiter = waiter
            try:
                pending: set[asyncio.Future[Any]] = {waiter, lost}
                done, _ = await asyncio.wait(pending, timeout=max(0.0, deadline - loop.time()),
                                            return_when=asyncio.FIRST_COMPLETED)
            finally:
                core.supervisor_waiter = None
                if not waiter.done():
                    waiter.cancel()
            if waiter in done:
                event = waiter.result()
                if isinstance(event, HandshakeFailed):
                    raise HandshakeError(f"{core.url}: {event.error}")
                if isinstance(event, kind):
                    return event
                continue  # e.g. a STATE of the old session while waiting for the reply
            if lost in done:
                raise LinkError(f"{core.url}: link closed while waiting for {what}")
            raise HandshakeError(f"{core.url}: no {what} within {timeout:.1f} s")
