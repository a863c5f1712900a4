"""What the REST API needs of the daemon, as protocols with no web framework in them.

Both ends of the HTTP process's channel build on these (`wire`, `supervisor`), and the daemon imports them without
loading FastAPI, Starlette or uvicorn, which only its HTTP process needs (~25 MB of memory it would otherwise hold).
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Sequence
from typing import Protocol

from kinematics import FKSolution, Geometry, IKSolution, Pose, forward, inverse
from service.model import GoalAccepted, StateSnapshot

__all__ = ["ControllerAPI", "GeometryKinematics", "KinematicsAPI", "MetricsRender"]

MetricsRender = Callable[[], Awaitable[tuple[bytes, str]]]
"""Renders the Prometheus exposition: (body, content type)."""


class ControllerAPI(Protocol):
    """The part of `service.controller.Controller` the REST API uses (see docs/architecture.md).

    Every call is async, reading the state too: in the daemon the API runs in a process of its own, and each
    call is a message to the controller (`service.api.client.RemoteController`).
    """

    robot: str
    geometry: Geometry

    async def read_snapshot(self) -> StateSnapshot: ...

    async def enable(self) -> None: ...

    async def disable(self) -> None: ...

    async def stop(self) -> None: ...

    async def reset(self) -> None: ...

    async def submit_goal(
        self, pose: Pose, *, duration: float | None = None, relative: bool = False
    ) -> GoalAccepted: ...


class KinematicsAPI(Protocol):
    """The stateless kinematics of /v1/kinematics/*, on the robot's geometry, SI units.

    Async like `ControllerAPI`: in the daemon's HTTP process each is a call to the daemon, which solves with its
    geometry (`service.api.client.RemoteController`), so that process never loads the compiled solvers.
    """

    async def inverse_kinematics(self, pose: Pose) -> IKSolution: ...

    async def forward_kinematics(self, drive_angles: Sequence[float], seed: Pose | None = None) -> FKSolution: ...


class GeometryKinematics:
    """`KinematicsAPI` solved in this process: the daemon's answer to those calls, and an app's own otherwise.

    Args:
        geometry: the robot's geometry; forward kinematics without a seed start from its home pose.
    """

    def __init__(self, geometry: Geometry) -> None:
        self.geometry = geometry

    async def inverse_kinematics(self, pose: Pose) -> IKSolution:
        """Raises `kinematics.UnreachablePose` naming the arms that cannot reach."""
        return inverse(self.geometry, pose)

    async def forward_kinematics(self, drive_angles: Sequence[float], seed: Pose | None = None) -> FKSolution:
        """Raises `kinematics.ForwardKinematicsDiverged` (no pose near the seed) or `PoseError` (not 6 angles)."""
        return forward(self.geometry, drive_angles, self.geometry.home if seed is None else seed)
