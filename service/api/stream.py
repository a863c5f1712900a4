"""The console's state stream: one reader of the daemon's state for every browser, decimated, as server-sent events.

A browser watching the robot wants the state at a rate a screen can show, not the loop's 500 Hz. `StateStream`
reads the latest state (`RestAPI.read_state`: in the daemon's HTTP process, one request on the snapshot channel)
at most `MAX_RATE_HZ` times a second, and only while some browser listens; every subscriber gets the same
encoded bytes. So the daemon's cost is one state read per period whatever the number of browsers (the page
itself, `docs/console.md`, measures it), and a browser that reads slowly is sent the newest state when it is
ready again, never a backlog: each subscriber holds one state, and a bounded list of events.

The events are the daemon's own (`RestAPI.read_events`: mode changes with their reason, faults, goals accepted,
replaced and finished with their result), read with each state, so none is missed between two reads; the link's
going and coming, which is not an event of the daemon's, is derived from consecutive states. Without an event
source (`read_events` None) every event is derived from the states, as far as they show it.

When a read fails (the daemon gone, or its core not answering) every stream ends with an ``unavailable`` event
naming why; the page reconnects. That is also how the streams end when the daemon closes its HTTP process:
uvicorn waits for open responses before it exits, and a stream never ends by itself.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import logging
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

from service.api.contract import Refusal, State

__all__ = ["MAX_RATE_HZ", "StateStream", "Subscription", "derive_events", "link_events", "sse"]

log = logging.getLogger(__name__)

MAX_RATE_HZ = 50.0
# A state is sent at least this often even when nothing changed (link down: the sequence stands still), so the
# page can tell a quiet daemon from a dead connection.
_IDLE_RESEND_S = 1.0
# Events a subscriber may fall behind by before the oldest are dropped (a browser tab in the background).
_EVENT_BACKLOG = 256


def sse(event: str, data: Any) -> bytes:
    """One server-sent event: ``event: <event>`` and ``data:`` the compact JSON of ``data``.

    Args:
        event: the event's name (``state``, ``event``, ``unavailable``).
        data: JSON-ready data.

    Returns:
        The event's bytes, blank line included. JSON never holds a raw newline, so one ``data:`` line does.
    """
    return f"event: {event}\ndata: {json.dumps(data, separators=(',', ':'), allow_nan=False)}\n\n".encode()


def derive_events(previous: State | None, state: State) -> list[dict[str, Any]]:
    """What changed from ``previous`` to ``state``, as events in the Zenoh events' shape (``kind`` and fields).

    Args:
        previous: the state read before, or None for the first one (no events then: nothing changed yet).
        state: the state just read (GET /v1/state's body).

    Returns:
        ``link`` (``connected``), ``mode`` (``mode``, ``previous``), ``fault`` (``code``, ``message``),
        ``goal_ended`` (``id``) and ``goal_accepted`` (``id``, ``pose``, ``duration``), each with ``stamp``.
    """
    if previous is None:
        return []
    stamp = state.get("stamp")
    events = link_events(previous, state)
    if previous["mode"] != state["mode"]:
        events.append({"kind": "mode", "stamp": stamp, "mode": state["mode"], "previous": previous["mode"]})
    fault = state["fault"]
    if fault is not None and fault != previous["fault"]:
        events.append({"kind": "fault", "stamp": stamp, "code": fault["code"], "message": fault["message"]})
    old_goal, goal = previous["goal"], state["goal"]
    old_id = None if old_goal is None else old_goal["id"]
    new_id = None if goal is None else goal["id"]
    if old_id != new_id:
        if old_id is not None:
            events.append({"kind": "goal_ended", "stamp": stamp, "id": old_id})
        if goal is not None:
            events.append({"kind": "goal_accepted", "stamp": stamp, "id": new_id, "pose": goal["pose"],
                           "duration": goal["duration"]})
    return events


def link_events(previous: State | None, state: State) -> list[dict[str, Any]]:
    """``link`` (``connected``, ``stamp``) if the link came or went from ``previous`` to ``state``: the one event the
    daemon does not send itself."""
    if previous is None or previous["link"]["connected"] == state["link"]["connected"]:
        return []
    return [{"kind": "link", "stamp": state.get("stamp"), "connected": state["link"]["connected"]}]


def _changed(previous: State | None, state: State) -> bool:
    if previous is None:
        return True
    return any(previous.get(key) != state.get(key) for key in ("sequence", "mode", "fault", "goal", "link"))


class Subscription:
    """One browser's place on a `StateStream`: the newest state not yet sent, and the events since.

    Iterate with ``async for chunk in subscription`` (bytes of server-sent events) until it ends; `close` it
    when the browser leaves.
    """

    def __init__(self, stream: StateStream) -> None:
        self._stream = stream
        self._state: bytes | None = None
        self._events: collections.deque[bytes] = collections.deque(maxlen=_EVENT_BACKLOG)
        self._end: bytes | None = None
        self._wake = asyncio.Event()
        self.closed = False

    def _offer(self, events: list[bytes], state: bytes) -> None:
        self._events.extend(events)
        self._state = state  # the newest wins: a slow reader never gets a backlog of states
        self._wake.set()

    def _finish(self, last: bytes) -> None:
        self._end = last
        self._wake.set()

    def __aiter__(self) -> AsyncIterator[bytes]:
        return self._chunks()

    async def _chunks(self) -> AsyncIterator[bytes]:
        # The reconnection delay EventSource-style readers use, then a comment, so the headers leave at once.
        yield b"retry: 1000\n: hexapod state stream\n\n"
        while not self.closed:
            await self._wake.wait()
            self._wake.clear()
            parts = list(self._events)
            self._events.clear()
            if self._state is not None:
                parts.append(self._state)
                self._state = None
            if self._end is not None:
                parts.append(self._end)
            if parts:
                yield b"".join(parts)
            if self._end is not None:
                return

    def close(self) -> None:
        """Leave the stream (idempotent); the stream stops reading once nobody listens."""
        if not self.closed:
            self.closed = True
            self._wake.set()
            self._stream._leave(self)


class StateStream:
    """The latest state, read at most `rate_hz` times a second while anyone subscribes, fanned out as SSE bytes.

    Args:
        read: reads the latest state (`RestAPI.read_state`); a `Refusal` (503 `core_unavailable`) ends every
            subscription with an ``unavailable`` event.
        read_events: the daemon's events after a number (`RestAPI.read_events`), read with each state; None:
            the events are derived from the states (`derive_events`).
        rate_hz: the most reads (and so states sent to each subscriber) per second; at most `MAX_RATE_HZ`.

    Raises:
        ValueError: ``rate_hz`` not in (0, `MAX_RATE_HZ`].
    """

    def __init__(self, read: Callable[[], Awaitable[State]], *,
                 read_events: Callable[[int | None], Awaitable[dict[str, Any]]] | None = None,
                 rate_hz: float = MAX_RATE_HZ) -> None:
        if not 0.0 < rate_hz <= MAX_RATE_HZ:
            raise ValueError(f"rate_hz must be in (0, {MAX_RATE_HZ:g}], got {rate_hz!r}")
        self._read = read
        self._read_events = read_events
        self.period = 1.0 / rate_hz
        self._subscribers: set[Subscription] = set()
        self._task: asyncio.Task[None] | None = None
        self.reads = 0  # states read from the daemon, for the tests and the measurements

    @property
    def subscribers(self) -> int:
        return len(self._subscribers)

    def subscribe(self) -> Subscription:
        """A new subscription; the first one starts the reading."""
        subscription = Subscription(self)
        self._subscribers.add(subscription)
        if self._task is None or self._task.done():
            self._task = asyncio.get_running_loop().create_task(self._run(), name="console-state-stream")
        return subscription

    def _leave(self, subscription: Subscription) -> None:
        self._subscribers.discard(subscription)
        if not self._subscribers and self._task is not None:
            self._task.cancel()  # mid-read too: the snapshot channel drops a request nobody waits for

    async def close(self) -> None:
        """End every subscription and stop reading."""
        for subscription in list(self._subscribers):
            subscription._finish(b"")
            subscription.close()
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        previous: State | None = None
        sent_at = -_IDLE_RESEND_S
        after: int | None = None  # the first read asks only where the daemon's events are up to
        while self._subscribers:
            started = loop.time()
            try:
                state = await self._read()
                news: list[dict[str, Any]] = []
                if self._read_events is not None:
                    answer = await self._read_events(after)
                    after, news = int(answer["last"]), list(answer["events"])
            except Refusal as exc:
                self._end_all(sse("unavailable", exc.detail))
                return
            except Exception as exc:  # never out of the stream's task unseen; the page reconnects
                log.exception("console stream: reading the state failed")
                self._end_all(sse("unavailable", {"error": "internal", "message": f"{type(exc).__name__}: {exc}"}))
                return
            self.reads += 1
            now = loop.time()
            if news or _changed(previous, state) or now - sent_at >= _IDLE_RESEND_S:
                found = derive_events(previous, state) if self._read_events is None else link_events(previous, state)
                events = [sse("event", event) for event in [*news, *found]]
                body = sse("state", state)
                for subscription in self._subscribers:
                    subscription._offer(events, body)
                previous, sent_at = state, now
            # A period from the start of this read: a slow read shortens the wait rather than lowering the rate,
            # and two reads are never closer than a period (no burst to catch up after a stall).
            await asyncio.sleep(max(started + self.period - loop.time(), 0.0))

    def _end_all(self, last: bytes) -> None:
        for subscription in list(self._subscribers):
            subscription._finish(last)
        self._subscribers.clear()
