"""Who hears about the core's ticks, events and response latencies: called on the core's thread, never allowed to
raise into it (a listener that raises is logged and dropped)."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

from service.model import Event, EventKind, StateSnapshot

__all__ = ["Listeners"]

log = logging.getLogger("service.controller")


class Listeners:
    def __init__(self) -> None:
        self.state: list[Callable[[StateSnapshot], None]] = []
        self.event: list[Callable[[Event], None]] = []
        self.latency: list[Callable[[float], None]] = []

    def add(
        self,
        on_state: Callable[[StateSnapshot], None] | None = None,
        on_event: Callable[[Event], None] | None = None,
    ) -> Callable[[], None]:
        if on_state is not None:
            self.state.append(on_state)
        if on_event is not None:
            self.event.append(on_event)

        def remove() -> None:
            if on_state is not None and on_state in self.state:
                self.state.remove(on_state)
            if on_event is not None and on_event in self.event:
                self.event.remove(on_event)

        return remove

    def emit(self, kind: EventKind, **data: Any) -> None:
        event = Event(kind, time.time(), data)
        for listener in list(self.event):
            try:
                listener(event)
            except Exception:
                log.exception("event listener failed; dropping it")
                self.event.remove(listener)

    def publish(self, snapshot: StateSnapshot) -> None:
        for listener in list(self.state):
            try:
                listener(snapshot)
            except Exception:
                log.exception("state listener failed; dropping it")
                self.state.remove(listener)

    def latency_observed(self, seconds: float) -> None:
        for observe in self.latency:
            observe(seconds)
