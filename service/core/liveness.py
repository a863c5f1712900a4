"""Is the MCU still talking? The stale-MCU timer and the dead-link timer of one connection, on the core's loop.

One lazy timer, not one per tick: when it fires it looks at the time of the last STATE and re-arms itself for
the remainder, so the hot path only stores a timestamp. What it concludes is `safety.judge_silence`'s (pure):
a timer that woke far too late is this host's stall, counted and looked at again, never blamed on the MCU; bytes
waiting unread are read first. The MCU's own watchdog stays the hard safety line.

It sees the core through the callables it is given, and nothing else of it.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

from service.core.safety import Fault, Silence, judge_silence

__all__ = ["Liveness", "Watched"]

log = logging.getLogger("service.controller")


@dataclass(frozen=True, slots=True)
class Watched:
    """What the timers read and tell.

    Attributes:
        last_state: the host's monotonic time of the last STATE handled.
        unread: bytes waiting on the link, unread.
        stale: the MCU went silent: latch this fault (the core decides whether its mode has one to latch).
        host_stall: the check woke too late to judge.
        dead: silent for longer than a handshake may take: start the connection over.
    """

    last_state: Callable[[], float]
    unread: Callable[[], int]
    stale: Callable[[Fault], None]
    host_stall: Callable[[], None]
    dead: Callable[[], None]


class Liveness:
    """The timers of one connection: `start` once it is up, `cancel` when it goes.

    Args:
        loop: the core's loop.
        watched: what the timers read and tell.
        bound: s, the longest gap in the STATE frames that is not the MCU going silent.
        period: s, the control period.
        dead_after: s of silence after which the connection is started over.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, watched: Watched, *, bound: float, period: float,
                 dead_after: float) -> None:
        self.loop = loop
        self.watched = watched
        self.bound = bound
        self.period = period
        self.dead_after = dead_after
        # Later than this past its due time, the timer's own lateness says the host was not running.
        self.stall_slack = max(bound / 2, 2 * period)
        self._stale: asyncio.TimerHandle | None = None
        self._dead: asyncio.TimerHandle | None = None
        self._due = 0.0

    def start(self) -> None:
        self._arm(self.bound)

    def cancel(self) -> None:
        for timer in (self._stale, self._dead):
            if timer is not None:
                timer.cancel()
        self._stale = self._dead = None

    def _arm(self, delay: float) -> None:
        self._due = time.monotonic() + delay
        self._stale = self.loop.call_later(delay, self._fire)

    def _fire(self) -> None:
        self._stale = None
        watched = self.watched
        now = time.monotonic()
        last = watched.last_state()
        verdict = judge_silence(now=now, due=self._due, last_state=last, unread=watched.unread(), bound=self.bound,
                                stall_slack=self.stall_slack)
        if verdict is Silence.FINE:
            if self._dead is not None:  # frames flow again after a silence
                self._dead.cancel()
                self._dead = None
            self._arm(max(self.bound - (now - last), 1e-4))
            return
        if verdict is Silence.HOST_STALL:
            watched.host_stall()
            log.warning("host stall: the stale-MCU check ran %.1f ms late; not judging the MCU on it",
                        (now - self._due) * 1e3)
            self._arm(self.bound)
            return
        if verdict is Silence.UNREAD:
            self._arm(min(self.period, self.bound))
            return
        watched.stale(Fault("stale_mcu", f"no STATE from the MCU for {(now - last) * 1000:.1f} ms "
                                         f"(limit {self.bound * 1000:.1f} ms)"))
        self._arm(self.bound)
        if self._dead is None:
            self._dead = self.loop.call_later(self.dead_after, self._on_dead)

    def _on_dead(self) -> None:
        self._dead = None
        if time.monotonic() - self.watched.last_state() < self.bound:
            return
        log.warning("MCU silent for %.1f s: reconnecting", self.dead_after)
        self.watched.dead()
