"""The daemon's answers: the REST API's plain-data calls (`service.api.contract.RestAPI`) run on the controller.

Two users, one code path for the routes: an app in one process with the controller (tests, and the daemon's
``HEXAPOD_HTTP=inline``), through `LocalAPI`, and the daemon answering its HTTP process's calls
(`service.daemon.http_process`), through the table `answers` makes. Here SI objects become plain data in mm/deg
(through `service.views`), plain data becomes `kinematics.Pose`, and every refusal becomes a `Refusal`
(`service.daemon.refusals`); nothing numpy leaves.

Commands are not written out here: each runs as the `Controller` method of its declared name
(`service.commands`), with its request's fields as keyword arguments and its answer checked against its declared
result. What differs between the two sides' units is converted by type, once for every command: a pose in
mm/deg (`PoseIn`) is made a `kinematics.Pose` on the way in, and an answer's dataclass (`GoalAccepted`) plain
data on the way out.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import functools
import json
import logging
import math
import threading
from collections.abc import Awaitable, Callable, Iterable, Iterator, Mapping, Sequence
from typing import Any, Protocol

from pydantic import BaseModel

from kinematics import Geometry, Pose, forward, inverse
from service import views
from service.api.contract import EVENT_BACKLOG, MetricsRender, PoseMapping, State
from service.api.snapshots import encode_plain
from service.api.wire import QUERIES, calls
from service.commands import COMMANDS, Command, ResultMismatch, check_result
from service.daemon.refusals import plain, refusal
from service.model import Event, GoalAccepted, StateSnapshot
from service.schemas import PoseIn

__all__ = ["Answer", "CoreAPI", "EventLog", "LocalAPI", "answers", "encode_state", "refused", "run_command"]

log = logging.getLogger(__name__)
_warned_not_plain = False

Answer = Callable[..., Awaitable[Any]]
"""A call of the HTTP process answered in the daemon: its keyword arguments in, plain data out."""


class CoreAPI(Protocol):
    """The part of `service.controller.Controller` the REST API runs on, SI units (see docs/architecture.md).

    Besides these, each declared command's method (``enable()``, ``stop()``, ...), found by its name.
    """

    robot: str
    geometry: Geometry

    def add_listener(self, *, on_state: Callable[[StateSnapshot], None] | None = None,
                     on_event: Callable[[Event], None] | None = None) -> Callable[[], None]: ...

    async def read_snapshot(self) -> StateSnapshot: ...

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


# ------------------------------------------------------------------------------------------------ the commands


def _si_argument(value: Any) -> Any:
    """A request field as the controller takes it: a pose in mm/deg as a `Pose`, another model as its dict."""
    if isinstance(value, PoseIn):
        return views.pose_from_dict(value.model_dump())
    if isinstance(value, BaseModel):
        return value.model_dump()
    return value


def _plain_answer(value: Any) -> Any:
    """What a controller method returned, as plain data: a `Pose` in mm/deg, a dataclass as its fields."""
    if isinstance(value, Pose):
        return views.pose_dict(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain_answer(getattr(value, f.name)) for f in dataclasses.fields(value)}
    return plain(value)


async def run_command(controller: Any, command: Command, request: BaseModel | None) -> Any:
    """Run ``command`` on ``controller``: its method of the command's name, the request's fields as keywords.

    Args:
        controller: the daemon's `Controller` (a `CoreAPI` with the commands' methods).
        command: the declaration.
        request: an instance of ``command.request`` (None for a command without one).

    Returns:
        The answer, checked against ``command.result`` (`service.commands.check_result`): plain data, or None.

    Raises:
        Refusal: the controller refused (wrong mode, a path it cannot take, ...).
        ResultMismatch: the answer does not fit the declared result, a bug: the REST API's 500.
        TypeError: the request is not of the declared type (a bug as well).
    """
    if (request is None) != (command.request is None) or (
            command.request is not None and not isinstance(request, command.request)):
        raise TypeError(f"{command.name} takes {command.request and command.request.__name__}, "
                        f"not {type(request).__name__}")
    arguments = {} if request is None else {name: _si_argument(getattr(request, name))
                                            for name in type(request).model_fields}
    # Its own method where the controller has one (a goal is planned before it reaches the core's loop), else
    # the core's command of that name: a new command needs nothing here, nor in the controller.
    method = getattr(controller, command.name, None)
    with refused():
        answer = await (method(**arguments) if method is not None else controller.run(command.name, **arguments))
    try:
        return check_result(command, _plain_answer(answer))
    except ResultMismatch as exc:
        log.error("%s", exc)
        raise


async def _answer_call(api: LocalAPI, command: Command, /, **fields: Any) -> Any:
    """A command call from the HTTP process: its request's fields, validated again against the declared type."""
    if command.request is None:
        if fields:
            raise TypeError(f"{command.name} takes no request, got {sorted(fields)}")
        return await api.command(command, None)
    # As JSON would be read: the request's schema, which both ends agree on (`service.api.wire.CHANNEL`).
    return await api.command(command, command.request.model_validate_json(json.dumps(fields)))


# ------------------------------------------------------------------------------------------------- the events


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

    async def command(self, command: Command, request: BaseModel | None) -> Any:
        return await run_command(self.controller, command, request)

    async def inverse_kinematics(self, pose: PoseMapping) -> dict[str, Any]:
        with refused():
            return views.inverse_dict(inverse(self._geometry, views.pose_from_dict(pose)))

    async def forward_kinematics(
        self, drive_angles: Sequence[float], seed: PoseMapping | None = None
    ) -> dict[str, Any]:
        start = self._geometry.home if seed is None else views.pose_from_dict(seed)
        with refused():
            return views.forward_dict(forward(self._geometry, [math.radians(a) for a in drive_angles], start))


def answers(
    controller: CoreAPI, render_metrics: MetricsRender, commands: Iterable[Command] = COMMANDS
) -> dict[str, Answer]:
    """What answers each call of the HTTP process (`service.api.wire.calls`): `LocalAPI` on ``controller``, a
    command by its declaration (its request's fields as keywords), and the metrics page."""
    commands = tuple(commands)
    api = LocalAPI(controller)
    table: dict[str, Answer] = {name: getattr(api, name) for name in QUERIES - {"render_metrics"}}
    table["render_metrics"] = render_metrics
    for command in commands:
        table[command.name] = functools.partial(_answer_call, api, command)
    assert set(table) == calls(commands), "a call without an answer, or an answer to no call"
    return table
