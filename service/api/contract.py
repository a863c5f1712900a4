"""What the REST routes need of the daemon, in plain data: protocols, and the refusals they raise.

Plain data means JSON-ready dicts, lists, strings and numbers, in the external units (millimetres, degrees,
seconds): what a request body holds and what a response body will. The HTTP process runs on nothing else, so
it imports neither numpy nor the kinematics (~20 MiB of its memory); the daemon turns its controller's SI objects
into these (`service.daemon.LocalAPI`, which also serves one-process mode). No web framework here either:
the daemon imports this module and must not load FastAPI, Starlette or uvicorn.

The commands are not methods here: each is a declaration (`service.commands`), run through `command`.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

if TYPE_CHECKING:
    from pydantic import BaseModel

    from service.commands import Command

__all__ = [
    "EVENT_BACKLOG",
    "ControllerAPI",
    "KinematicsAPI",
    "MetricsRender",
    "PoseMapping",
    "Refusal",
    "RemoteError",
    "RestAPI",
    "State",
    "Unavailable",
]

EVENT_BACKLOG = 256
"""Events the daemon keeps for `ControllerAPI.read_events` (a console reads them 50 times a second)."""

MetricsRender = Callable[[], Awaitable[tuple[bytes, str]]]
"""Renders the Prometheus exposition: (body, content type)."""

State = dict[str, Any]
"""A snapshot as GET /v1/state returns it: `service.views.state_dict(snapshot, full=True)`. Shared by every read
of that snapshot: read it, never change it."""

PoseMapping = Mapping[str, float]
"""A pose as the REST API takes and gives it: x, y, z [mm], roll, pitch, yaw [deg]."""


class ControllerAPI(Protocol):
    """The controller as the REST routes use it: its state and its commands, in plain data.

    Every call is async, reading the state too: in the daemon the API runs in a process of its own, and each call
    is a message to the controller (`service.api.client.RemoteController`). Each refusal is a `Refusal`.
    """

    robot: str
    geometry: Mapping[str, Any]
    """GET /v1/geometry's body: `Geometry.to_mapping()` and the home pose."""

    async def read_state(self) -> State: ...

    async def read_events(self, after: int | None = None) -> dict[str, Any]:
        """The daemon's events numbered after `after`, oldest first, as the Zenoh events carry them (``kind``,
        ``stamp`` and their fields): ``{"last": n, "events": [...]}``, ``n`` the number of the newest event. Only
        the last `EVENT_BACKLOG` are kept; `after` None (or a number from before a restart) gives none, and the
        number to ask after."""
        ...

    async def command(self, command: Command, request: BaseModel | None) -> Any:
        """Run the declared ``command`` with ``request`` (an instance of its `Command.request`, None without one).

        Returns:
            Its answer, checked against its `Command.result` in the daemon: that model's fields as plain data,
            or None for a command that answers nothing of its own.
        """
        ...


class KinematicsAPI(Protocol):
    """The stateless kinematics of /v1/kinematics/*, on the robot's geometry; each returns the route's body.

    In the daemon's HTTP process each is a call to the daemon, which solves with its geometry, so that process
    never loads the compiled solvers. Each refusal (unreachable, fk_diverged) is a `Refusal`.
    """

    async def inverse_kinematics(self, pose: PoseMapping) -> dict[str, Any]: ...

    async def forward_kinematics(
        self, drive_angles: Sequence[float], seed: PoseMapping | None = None
    ) -> dict[str, Any]:
        """``drive_angles`` in degrees; without a seed, Newton starts from the home pose."""
        ...


@runtime_checkable
class RestAPI(ControllerAPI, KinematicsAPI, Protocol):
    """Everything an app is built around (`service.api.create_app`)."""


class Refusal(Exception):
    """A request the daemon refused, as its HTTP answer: the status, and the body's ``detail`` (plain data).

    Raised by the plain API for every refusal of the controller, the planner or the kinematics, and rendered by
    `service.api.errors` as ``{"detail": detail}``. It crosses the process boundary as it is.

    Args:
        status: the HTTP status (409, 422, 503).
        detail: JSON-ready, with at least ``error`` (a code) and ``message``.
    """

    def __init__(self, status: int, detail: dict[str, Any]) -> None:
        super().__init__(str(detail.get("message", "")))
        self.status = status
        self.detail = detail


class Unavailable(Refusal):
    """The daemon is gone, or its control core did not answer in time: 503 ``core_unavailable``."""

    def __init__(self, message: str) -> None:
        super().__init__(503, {"error": "core_unavailable", "message": message})


class RemoteError(Exception):
    """An unexpected error in the daemon, of a class this process does not import: its name and message.

    Rendered as the 500 that error would have been in one process (`service.api.errors.CatchAllMiddleware`).
    """

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind
