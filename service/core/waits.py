"""The commands waiting for the MCU (an ENABLE's confirmation, a CLEAR_FAULT's), as futures by generation, each
with its timeout. What ends one is the decider's to say (`decider.Settle`); this only keeps the futures."""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from service.model import ControllerError

__all__ = ["Waits"]


class Waits:
    """Futures by generation. `on_timeout(generation)` is called on the loop when one's timeout passes unsettled.

    Args:
        on_timeout: asks the decider what the timeout of that generation's command decides.
    """

    def __init__(self, on_timeout: Callable[[int], None]) -> None:
        self._on_timeout = on_timeout
        self._waiting: dict[int, tuple[asyncio.Future[None], asyncio.TimerHandle]] = {}

    def __len__(self) -> int:
        return len(self._waiting)

    def add(self, loop: asyncio.AbstractEventLoop, generation: int, timeout: float) -> asyncio.Future[None]:
        future: asyncio.Future[None] = loop.create_future()
        self._waiting[generation] = (future, loop.call_later(timeout, self._on_timeout, generation))
        return future

    def settle(self, generation: int, error: ControllerError | None) -> None:
        """The command of `generation` is over (`error` None: done); its timeout will not fire."""
        waiting = self._waiting.pop(generation, None)
        if waiting is None:
            return
        future, timer = waiting
        timer.cancel()
        if future.done():  # its caller went away (a cancelled request): nobody to tell
            return
        if error is None:
            future.set_result(None)
        else:
            future.set_exception(error)
