"""The Zenoh state bus: publishes the snapshots and events it is handed, answers queries with the latest.

The bus knows nothing of the controller. `attach` is the thin join: it subscribes the bus to any object with
`add_listener` and `snapshot` (the `StateSource` protocol), so tests and the benchmark drive the bus directly.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import zenoh

from service.bus._config import check_robot_name, events_key, state_key
from service.bus._errors import BusConfigError, BusError
from service.model import Event, StateSnapshot
from service.views import event_dict, state_dict, state_json

__all__ = ["BusStats", "StateBus", "StateSource", "attach"]

log = logging.getLogger(__name__)

# A broken network must not flood the log at the tick rate: log the first failure, then one in this many.
_LOG_EVERY = 1000


def _matching(status: Any) -> bool:
    # The stub says bool, but eclipse-zenoh 1.10 returns a MatchingStatus object, which is always truthy.
    return bool(getattr(status, "matching", status))


class StateSource(Protocol):
    """What `attach` needs from a controller."""

    def snapshot(self) -> StateSnapshot: ...

    def add_listener(
        self,
        *,
        on_state: Callable[[StateSnapshot], None] | None = None,
        on_event: Callable[[Event], None] | None = None,
    ) -> Callable[[], None]: ...


@dataclass(frozen=True, slots=True)
class BusStats:
    """Counters: states_seen counts every call; states_published those put on the network (decimation let them
    through and some subscriber was listening)."""

    states_seen: int
    states_published: int
    events_published: int
    publish_errors: int
    queries_answered: int


class StateBus:
    """Publishes one robot's state and events on ``hexapod/<robot>/state`` and ``hexapod/<robot>/events``.

    Args:
        session: an open Zenoh session; the bus declares on it but does not close it.
        robot: the robot name that namespaces the keys (letters, digits, '-', '_').
        decimation: publish every Nth state sample (1: every tick). Events are never decimated.

    Raises:
        InvalidRobotName: bad `robot` (field ``robot``).
        BusConfigError: `decimation` below 1 (field ``state_decimation``).
    """

    def __init__(self, session: zenoh.Session, robot: str, *, decimation: int = 1) -> None:
        self.robot = check_robot_name(robot)
        if isinstance(decimation, bool) or not isinstance(decimation, int) or decimation < 1:
            raise BusConfigError("state_decimation", f"must be an integer >= 1, got {decimation!r}")
        self.decimation = decimation
        self.state_key = state_key(robot)
        self.events_key = events_key(robot)
        self._session = session
        self._state_pub: zenoh.Publisher | None = None
        self._event_pub: zenoh.Publisher | None = None
        self._queryable: zenoh.Queryable[None] | None = None
        self._matching_listener: Any = None
        # Whether any subscriber listens on the state key, kept by a matching listener: asking the publisher
        # on every tick (`matching_status`) cost ~15 µs of the control loop's time.
        self._listened = False
        self._latest: StateSnapshot | None = None
        self._source: Callable[[], StateSnapshot | None] = lambda: self._latest
        self._seen = 0
        self._published = 0
        self._events = 0
        self._errors = 0
        self._queries = 0
        # Guards the publishers: start/close may come from another thread than the publishing ones.
        self._lock = threading.Lock()

    # -- lifecycle

    def start(self) -> StateBus:
        """Declare the two publishers and the queryable (once; later calls do nothing). Returns self.

        Raises:
            BusError: Zenoh refused a declaration (for instance, the session is closed).
        """
        with self._lock:
            if self._state_pub is not None:
                return self
            try:
                # DROP: the control loop must never wait on the network; a stalled subscriber loses samples.
                self._state_pub = self._session.declare_publisher(
                    self.state_key,
                    encoding=zenoh.Encoding.APPLICATION_JSON,
                    congestion_control=zenoh.CongestionControl.DROP,
                )
                # Events are rare and matter more: a higher priority keeps them from queueing behind samples.
                self._event_pub = self._session.declare_publisher(
                    self.events_key,
                    encoding=zenoh.Encoding.APPLICATION_JSON,
                    congestion_control=zenoh.CongestionControl.DROP,
                    priority=zenoh.Priority.DATA_HIGH,
                )
                self._queryable = self._session.declare_queryable(self.state_key, self._answer)
                # Listener first, then the current status: a change in between is reported, not lost.
                self._matching_listener = self._state_pub.declare_matching_listener(self._on_matching)
                self._listened = _matching(self._state_pub.matching_status)
            except zenoh.ZError as exc:
                self._undeclare()
                raise BusError(f"cannot declare {self.state_key} / {self.events_key}: {exc}") from exc
        return self

    def close(self) -> None:
        """Undeclare the publishers and the queryable. Idempotent; the session stays open."""
        with self._lock:
            self._undeclare()

    def _on_matching(self, status: Any) -> None:
        # Called on a Zenoh thread; a bool store is atomic, and publish_state reads it under no lock.
        self._listened = _matching(status)

    def _undeclare(self) -> None:
        self._listened = False
        for entity in (self._matching_listener, self._queryable, self._event_pub, self._state_pub):
            if entity is None:
                continue
            try:
                entity.undeclare()  # type: ignore[no-untyped-call, unused-ignore]
            except zenoh.ZError as exc:  # already gone with a closed session: nothing left to release
                log.debug("undeclare on %s: %s", self.state_key, exc)
        self._matching_listener = self._queryable = self._event_pub = self._state_pub = None

    def __enter__(self) -> StateBus:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- publishing (called from the control loop: cheap, never raises)

    @property
    def latest(self) -> StateSnapshot | None:
        """The last snapshot handed to `publish_state`, decimated or not."""
        return self._latest

    def publish_state(self, snapshot: StateSnapshot) -> None:
        """Remember `snapshot` as the latest and publish it if decimation lets it through. Never raises."""
        self._latest = snapshot
        n = self._seen
        self._seen = n + 1
        if n % self.decimation:
            return
        # The binding's publisher is not safe to use from two threads at once ("Already borrowed"): the lock
        # keeps `close` from another thread off it. Uncontended, it costs a fraction of a microsecond.
        with self._lock:
            pub = self._state_pub
            if pub is None:
                return
            try:
                # Serialising a sample nobody listens to costs tens of microseconds.
                if not self._listened:
                    return
                pub.put(state_json(snapshot))
            except Exception as exc:  # a publishing fault must never reach the control loop
                self._failed("state", exc)
            else:
                self._published += 1

    def publish_event(self, event: Event) -> None:
        """Publish `event` on the events key (never decimated). Never raises."""
        with self._lock:
            pub = self._event_pub
            if pub is None:
                return
            try:
                pub.put(json.dumps(event_dict(self.robot, event)))
            except Exception as exc:  # same rule as publish_state
                self._failed("event", exc)
            else:
                self._events += 1

    def _failed(self, what: str, exc: Exception) -> None:
        self._errors += 1
        if self._errors % _LOG_EVERY == 1:
            log.warning("zenoh: cannot publish %s on %s (%d failures so far): %s",
                        what, self.robot, self._errors, exc, exc_info=not isinstance(exc, zenoh.ZError))

    # -- the queryable

    def set_source(self, source: Callable[[], StateSnapshot | None] | None) -> None:
        """Answer queries from `source()` instead of the last published snapshot (None: back to that)."""
        self._source = source if source is not None else (lambda: self._latest)

    def _answer(self, query: zenoh.Query) -> None:
        # Runs on a Zenoh thread, where an exception would only be printed by the binding: log it instead.
        try:
            snapshot = self._source()
            if snapshot is None:
                query.reply_err(json.dumps({"error": "no state yet", "robot": self.robot}))
                return
            payload: dict[str, Any] = state_dict(snapshot, full=True)
            query.reply(self.state_key, json.dumps(payload), encoding=zenoh.Encoding.APPLICATION_JSON)
            self._queries += 1
        except Exception:  # a query must get some answer or time out cleanly
            log.exception("zenoh: cannot answer a state query for %s", self.robot)

    @property
    def has_subscribers(self) -> bool:
        """Whether some subscriber on the network matches the state key (False before `start`), as the
        matching listener last heard: what `publish_state` goes by."""
        return self._listened

    @property
    def stats(self) -> BusStats:
        """Counters since construction."""
        return BusStats(self._seen, self._published, self._events, self._errors, self._queries)


def attach(bus: StateBus, controller: StateSource) -> Callable[[], None]:
    """Feed `bus` from `controller`: its ticks and events are published, queries read `controller.snapshot()`.

    The bus must be started (and later closed) by the caller; this only wires it.

    Returns:
        detach: undoes the wiring (idempotent); the bus keeps its declarations.
    """
    unsubscribe = controller.add_listener(on_state=bus.publish_state, on_event=bus.publish_event)
    bus.set_source(controller.snapshot)
    done = False

    def detach() -> None:
        nonlocal done
        if done:
            return
        done = True
        unsubscribe()
        bus.set_source(None)

    return detach
