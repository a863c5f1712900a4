"""The HTTP process's side of the channel: `RemoteController`, the `DaemonAPI` the routes use.

Each method is a `Call` to the daemon, answered with a `CallResult` or `CallError` of the same number; state
reads take the snapshot channel (`SnapshotReader`). A command is `command` with its declaration
(`service.commands`): a call of the command's name with its validated request's fields. `RemoteController` has
a method of each command's name too, made from the declarations, not written per command. The kinematics
endpoints are calls too: the daemon solves with its geometry, so this process never loads the compiled solvers
(numba), about 150 MB it would otherwise hold. Everything is plain data both ways (`service.api.contract`): this
process imports neither numpy nor `kinematics`.
"""

from __future__ import annotations

import asyncio
import logging
import pickle
from collections.abc import Awaitable, Callable, Mapping, Sequence
from typing import Any

from pydantic import BaseModel

from service.api.contract import PoseMapping, State, Unavailable
from service.api.snapshots import SnapshotReader
from service.api.wire import (
    Call,
    CallError,
    CallResult,
    Message,
    Pending,
    read_message,
    send_message,
    unpack_exception,
)
from service.commands import COMMANDS, Command

__all__ = ["CALL_TIMEOUT_S", "RemoteController"]

log = logging.getLogger(__name__)

# A call that takes longer than this means the core is wedged; the request is answered 503, not left hanging.
CALL_TIMEOUT_S = 30.0


class RemoteController:
    """`DaemonAPI` in the HTTP process: each method is a call to the daemon, which runs it.

    Args:
        reader, writer: the main channel, after the hellos.
        robot, geometry: from the daemon's `WorkerSetup`; the geometry as GET /v1/geometry returns it.
        snapshots: the snapshot channel, which `read_state` takes.
    """

    def __init__(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, *, robot: str,
        geometry: Mapping[str, Any], snapshots: SnapshotReader,
    ) -> None:
        self.robot = robot
        self.geometry = geometry
        self._snapshots = snapshots
        self._reader = reader
        self._writer = writer
        self._waiting = Pending()
        self._lost: Unavailable | None = None
        # Closed until the daemon has heard `Listening`: uvicorn accepts requests a moment before the worker
        # sees that it started, and a call must not reach the daemon ahead of that message.
        self._open = asyncio.Event()

    def open(self) -> None:
        """Let calls go to the daemon (after `Listening` has been sent)."""
        self._open.set()

    async def read_state(self) -> State:
        return await self._snapshots.read()

    async def read_events(self, after: int | None = None) -> dict[str, Any]:
        events: dict[str, Any] = await self._call("read_events", after=after)
        return events

    async def command(self, command: Command, request: BaseModel | None) -> Any:
        # JSON-ready fields: the daemon reads them as JSON would be, against the same declared type.
        fields = {} if request is None else request.model_dump(mode="json")
        return await self._call(command.name, **fields)

    async def inverse_kinematics(self, pose: PoseMapping) -> dict[str, Any]:
        solution: dict[str, Any] = await self._call("inverse_kinematics", pose=dict(pose))
        return solution

    async def forward_kinematics(
        self, drive_angles: Sequence[float], seed: PoseMapping | None = None
    ) -> dict[str, Any]:
        solution: dict[str, Any] = await self._call("forward_kinematics", drive_angles=list(drive_angles),
                                                    seed=None if seed is None else dict(seed))
        return solution

    async def render_metrics(self) -> tuple[bytes, str]:
        rendered: tuple[bytes, str] = await self._call("render_metrics")
        return rendered

    async def run(self, on_message: Callable[[Message], None]) -> None:
        """Read the daemon's replies (and pass any other message to `on_message`) until it closes the socket."""
        try:
            while True:
                try:
                    message = await read_message(self._reader)
                except (pickle.UnpicklingError, AttributeError, ImportError, TypeError, ValueError) as exc:
                    # One reply we cannot read: its call times out (503); the others go on.
                    log.error("unreadable message from the daemon: %s: %s", type(exc).__name__, exc)
                    continue
                match message:
                    case None:
                        break
                    case CallResult(id=call_id, value=value):
                        if (future := self._waiting.take(call_id)) is not None:  # else it timed out already
                            future.set_result(value)
                    case CallError(id=call_id, exception=packed):
                        if (future := self._waiting.take(call_id)) is not None:
                            future.set_exception(unpack_exception(packed))
                    case _:
                        on_message(message)
        finally:
            self._lost = Unavailable("the daemon's control process is gone")
            self._snapshots.close()
            self._open.set()  # calls waiting to be let through fail now, not at their timeout
            self._waiting.fail_all(self._lost)

    async def _call(self, method: str, **kwargs: Any) -> Any:
        if self._lost is not None:
            raise Unavailable(str(self._lost))  # a new one: raising one instance again grows its traceback
        call_id, future = self._waiting.add()  # before sending: the answer may come back before we await it
        try:
            async with asyncio.timeout(CALL_TIMEOUT_S):
                await self._open.wait()
                if self._lost is not None:
                    raise Unavailable(str(self._lost))
                send_message(self._writer, Call(call_id, method, kwargs))
                return await future
        except TimeoutError:
            raise Unavailable(f"the control core did not answer {method} in {CALL_TIMEOUT_S:g} s") from None
        finally:
            self._waiting.discard(call_id)


def _command_method(command: Command) -> Callable[..., Awaitable[Any]]:
    """``RemoteController.<name>(request=None)``: ``command`` run with ``request``, for callers that name it."""

    async def method(self: RemoteController, request: BaseModel | None = None) -> Any:
        return await self.command(command, request)

    method.__name__ = command.name
    method.__qualname__ = f"RemoteController.{command.name}"
    method.__doc__ = f"{command.method} {command.path}: {command.summary}."
    return method


def _add_command_methods() -> None:
    for command in COMMANDS:
        if hasattr(RemoteController, command.name):  # a command named as a method would replace it
            raise ValueError(f"command {command.name!r} is named as a method of RemoteController")
        setattr(RemoteController, command.name, _command_method(command))


_add_command_methods()
