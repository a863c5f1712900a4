"""The in-memory pieces under the harness (tests/core/harness.py): an event loop on a virtual clock, the `time`
module as the core's modules see it there, the link, and a backoff that repeats exactly."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from service.link import LinkError
from service.reconnect import Backoff

if TYPE_CHECKING:
    from tests.core.harness import CoreHarness


class VirtualClockLoop(asyncio.SelectorEventLoop):
    """An event loop whose `time()` moves only by `advance`: timers fire after a known number of ticks.

    It must never wait with nothing ready (it would sleep the virtual delay in real time and find its clock
    unmoved): the harness runs it only on coroutines that yield with `asyncio.sleep(0)`.
    """

    def __init__(self) -> None:
        self._now = 0.0
        super().__init__()

    def time(self) -> float:
        return self._now

    def advance(self, seconds: float) -> None:
        self._now += seconds


class _LoopTime:
    """Stands in for the `time` module in the core's modules: `monotonic()` is the loop's clock, the rest real."""

    def __init__(self, loop: VirtualClockLoop) -> None:
        self._loop = loop

    def monotonic(self) -> float:
        return self._loop.time()

    def __getattr__(self, name: str) -> Any:
        return getattr(time, name)


class FixedBackoff(Backoff):
    """The same pause before every reconnect: runs repeat exactly."""

    def next_delay(self) -> float:
        return self.minimum


class FakeLink:
    """What the core and the supervisor need of `service.link.Link` (`open`, `is_open`, `write`, `unread`,
    `pause_until`, `resume`, `close`, `wait_closed`); writes go to the harness, and what the harness delivers goes
    to `on_data` as the link would hand it over."""

    def __init__(self, harness: CoreHarness, on_data: Callable[[bytes, float], None],
                 on_lost: Callable[[Exception | None], None]) -> None:
        self._harness = harness
        self.on_data = on_data
        self.on_lost = on_lost
        self._open = True
        self.paused_until: float | None = None  # loop time, while the core has reading paused
        self.held: list[bytes] = []  # what arrived meanwhile

    async def open(self) -> None:
        """Open at once: an in-memory link cannot fail to."""

    @property
    def is_open(self) -> bool:
        return self._open

    def write(self, data: bytes) -> None:
        if not self._open:
            raise LinkError("mem://: link is not open")
        self._harness.host_wrote(data)

    def unread(self) -> int:
        return sum(map(len, self.held))

    def pause_until(self, when: float) -> None:
        self.paused_until = when

    def resume(self) -> None:
        """As `Link.resume`: what waits is read at the loop's next turn."""
        if self.paused_until is not None:
            self.paused_until = None
            if self.held:
                self._harness.loop.call_soon(self._harness.deliver, [])

    def take(self, arrived: list[bytes]) -> list[bytes]:
        """The chunks the core reads now, of what arrived this tick: none while paused, else all that waits as
        one chunk (the OS's buffer read at once)."""
        if self.paused_until is not None and self._harness.loop.time() < self.paused_until - 1e-9:
            self.held.extend(arrived)
            return []
        self.paused_until = None
        if not self.held:
            return arrived
        chunk, self.held = b"".join([*self.held, *arrived]), []
        return [chunk]

    def close(self) -> None:
        self._open = False
        self.held = []

    async def wait_closed(self) -> None:
        """Closed at once: nothing to wait for (the supervisor awaits it after `link_lost`)."""
