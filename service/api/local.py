"""`LocalAPI`: the REST API's plain-data calls (`service.api.contract.RestAPI`) answered on a controller in this
process.

Two users, one code path for the routes: an app in one process with the controller (tests, and the daemon's
``HEXAPOD_HTTP=inline``), and the daemon answering its HTTP process's calls (`service.api.supervisor`). Here SI
objects become plain data in mm/deg (through `service.views`), plain data becomes `kinematics.Pose`, and every
refusal becomes a `Refusal` (`service.api.refusals`); nothing numpy leaves.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import math
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any, Protocol

from kinematics import Geometry, Pose, forward, inverse
from service import views
from service.api.contract import EVENT_BACKLOG, PoseMapping, State
from service.api.refusals import plain, refusal
from service.api.snapshots import encode_plain
from service.model import Event, GoalAccepted, StateSnapshot

__all__ = ["CoreAPI", "EventLog", "LocalAPI", "encode_state", "refused"]

log = logging.getLogger(__name__)
_warned_not_plain = False


class CoreAPI(Protocol):
    """The part of `service.controller.Controller` the REST API runs on, SI units (see docs/architecture.md)."""

    robot: str
    geometry: Geometry

    def add_listener(self, *, on_state: Callable[[StateSnapshot], None] | None = None,
                     on_event: Callable[[Event], None] | None = None) -> Callable[[], None]: ...

    async def read_snapshot(self) -> StateSnapshot: ...

    async def enable(self) -> None: ...

    async def disable(self) -> None: ...

    async def stop(self) -> None: ...

    async def reset(self) -> None: ...

    async def submit_goal(
        self, pose: Pose, *, duration: float | None = None, relative: bool = False
    ) -> GoalAccepted: ...


def encode_state(snapshot: StateSnapshot) -> bytes:
    """``snapshot`` as the snapshot channel carries it: GET /v1/state's body, plain data (`encode_plain`).

    A field that is not plain (a numpy number from the core) is made plain, at some cost, and said once.
    """
    global _warned_not_plain
    state = views.state_dict(snapshot, full=True)
    try:
        return encode_plain(state)
    except TypeError as exc:
        if not _warned_not_plain:
            _warned_not_plain = True
            log.warning("the state is not all plain data (%s); each snapshot is converted, slower", exc)
        return encode_plain(plain(state))


@contextlib.contextmanager
def refused() -> Iterator[None]:
    """Re-raise a refusal of the block as its `Refusal`; any other exception as it is."""
    try:
        yield
    except Exception as exc:
        answer = refusal(exc)
        if answer is None or answer is exc:
            raise
        raise answer from exc


class EventLog:
    """The controller's last `EVENT_BACKLOG` events, numbered, as plain data: recorded on the core's thread (the
    listener), read on another (`since`)."""

    def __init__(self, robot: str) -> None:
        self.robot = robot
        self._lock = threading.Lock()
        self._events: collections.deque[tuple[int, dict[str, Any]]] = collections.deque(maxlen=EVENT_BACKLOG)
        self._last = 0

    def record(self, event: Event) -> None:
        data = plain(views.event_dict(self.robot, event))
        with self._lock:
            self._last += 1
            self._events.append((self._last, data))

    def since(self, after: int | None) -> dict[str, Any]:
        with self._lock:
            last = self._last
            if after is None or after > last:
                return {"last": last, "events": []}
            return {"last": last, "events": [data for number, data in self._events if number > after]}


class LocalAPI:
    """`RestAPI` on ``controller``, in this process: what the routes call, in mm/deg, with SI inside.

    Args:
        controller: the daemon's `service.controller.Controller` (anything with `CoreAPI`); the kinematics are
            solved on its geometry, forward kinematics without a seed from its home pose.
    """

    def __init__(self, controller: CoreAPI) -> None:
        self.controller = controller
        self.robot = controller.robot
        self._geometry = controller.geometry
        self.geometry: Mapping[str, Any] = views.geometry_dict(controller.geometry)
        # The last snapshot read and its dict; the object is held so that its identity is not reused.
        self._snapshot: StateSnapshot | None = None
        self._state: State = {}
        self.events = EventLog(controller.robot)
        self._unlisten = controller.add_listener(on_event=self.events.record)

    async def read_state(self) -> State:
        with refused():
            snapshot = await self.controller.read_snapshot()
        if snapshot is not self._snapshot:
            self._state = views.state_dict(snapshot, full=True)
            self._snapshot = snapshot
        return self._state

    async def read_events(self, after: int | None = None) -> dict[str, Any]:
        return self.events.since(after)

    def close(self) -> None:
        """Stop recording the controller's events."""
        self._unlisten()

    async def enable(self) -> None:
        with refused():
            await self.controller.enable()

    async def disable(self) -> None:
        with refused():
            await self.controller.disable()

    async def stop(self) -> None:
        with refused():
            await self.controller.stop()

    async def reset(self) -> None:
        with refused():
            await self.controller.reset()

    async def submit_goal(
        self, pose: PoseMapping, *, duration: float | None = None, relative: bool = False
    ) -> dict[str, Any]:
        with refused():
            accepted = await self.controller.submit_goal(views.pose_from_dict(pose), duration=duration,
                                                         relative=relative)
        return {"id": str(accepted.id), "duration": plain(accepted.duration)}

    async def inverse_kinematics(self, pose: PoseMapping) -> dict[str, Any]:
        with refused():
            return views.inverse_dict(inverse(self._geometry, views.pose_from_dict(pose)))

    async def forward_kinematics(
        self, drive_angles: Sequence[float], seed: PoseMapping | None = None
    ) -> dict[str, Any]:
        start = self._geometry.home if seed is None else views.pose_from_dict(seed)
        with refused():
            return views.forward_dict(forward(self._geometry, [math.radians(a) for a in drive_angles], start))
