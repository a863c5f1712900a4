"""Is the MCU still talking? The stale-MCU timer and the dead-link timer, on the core's loop.

One lazy timer, not one per tick: when it fires it looks at the time of the last STATE and re-arms itself for
the remainder, so the hot path only stores a timestamp. What it concludes is `safety.judge_silence`'s (pure):
a timer that woke far too late is this host's stall, counted (`host_stalls`) and looked at again, never blamed on
the MCU; bytes waiting unread are read first. The MCU's own watchdog stays the hard safety line.
"""

from __future__ import annotations

import asyncio
import logging
import time
from typing import TYPE_CHECKING

from service.core.safety import Fault, Silence, judge_silence
from service.link import LinkError
from service.model import Mode

if TYPE_CHECKING:
    from service.core.core import ControlCore

__all__ = ["Liveness"]

log = logging.getLogger("service.controller")


class Liveness:
    def __init__(self, core: ControlCore) -> None:
        self.core = core
        settings = core.settings
        self.bound = settings.stale_bound
        # Later than this past its due time, the timer's own lateness says the host was not running.
        self.stall_slack = max(self.bound / 2, 2 * core.period)
        self.lost_future: asyncio.Future[Exception | None] | None = None
        self._stale: asyncio.TimerHandle | None = None
        self._dead: asyncio.TimerHandle | None = None
        self._due = 0.0

    def start(self, lost: asyncio.Future[Exception | None]) -> None:
        self.lost_future = lost
        self.core.last_state = time.monotonic()
        self._arm(self.bound)

    def lost(self, exc: Exception | None) -> None:
        """The link is gone (closed, reset, silent): the supervisor starts over."""
        if self.lost_future is not None and not self.lost_future.done():
            self.lost_future.set_result(exc)

    def cancel(self) -> None:
        for timer in (self._stale, self._dead):
            if timer is not None:
                timer.cancel()
        self._stale = self._dead = None

    def _arm(self, delay: float) -> None:
        loop = self.core.loop
        assert loop is not None
        self._due = time.monotonic() + delay
        self._stale = loop.call_later(delay, self._fire)

    def _fire(self) -> None:
        self._stale = None
        core = self.core
        if core.link is None:
            return
        now = time.monotonic()
        verdict = judge_silence(now=now, due=self._due, last_state=core.last_state, unread=core.link.unread(),
                                bound=self.bound, stall_slack=self.stall_slack)
        if verdict is Silence.FINE:
            if self._dead is not None:  # frames flow again after a silence
                self._dead.cancel()
                self._dead = None
            self._arm(max(self.bound - (now - core.last_state), 1e-4))
            return
        if verdict is Silence.HOST_STALL:
            core.recorder.host_stall()
            log.warning("host stall: the stale-MCU check ran %.1f ms late; not judging the MCU on it",
                        (now - self._due) * 1e3)
            self._arm(self.bound)
            return
        if verdict is Silence.UNREAD:
            self._arm(min(self.core.period, self.bound))
            return
        silent = now - core.last_state
        if core.modes.mode in (Mode.ENABLED, Mode.MOVING, Mode.DISABLED):
            core.enter_fault(Fault("stale_mcu", f"no STATE from the MCU for {silent * 1000:.1f} ms "
                                                f"(limit {self.bound * 1000:.1f} ms)"))
        self._arm(self.bound)
        # Silent for longer than a handshake may take: the MCU is gone or was reset; start over.
        if self._dead is None:
            loop = core.loop
            assert loop is not None
            self._dead = loop.call_later(core.settings.handshake_timeout, self._on_dead)

    def _on_dead(self) -> None:
        self._dead = None
        if time.monotonic() - self.core.last_state < self.bound:
            return
        log.warning("MCU silent for %.1f s: reconnecting", self.core.settings.handshake_timeout)
        self.lost(LinkError("MCU stopped sending STATE"))
