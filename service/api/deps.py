"""What a route can ask for: the controller of this app and, for commands, a valid bearer token.

Both are async on purpose: FastAPI runs a plain `def` dependency in a worker thread, and the API has no
blocking work that would justify one.
"""

from __future__ import annotations

import hmac
from collections.abc import Sequence
from typing import Annotated, Protocol

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from kinematics import FKSolution, Geometry, IKSolution, Pose, forward, inverse
from service.model import GoalAccepted, StateSnapshot

__all__ = [
    "ControllerAPI",
    "ControllerDep",
    "GeometryDep",
    "GeometryKinematics",
    "KinematicsAPI",
    "KinematicsDep",
    "get_controller",
    "get_kinematics",
    "require_token",
]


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


async def get_controller(request: Request) -> ControllerAPI:
    controller: ControllerAPI = request.app.state.controller
    return controller


ControllerDep = Annotated[ControllerAPI, Depends(get_controller)]


async def get_geometry(controller: ControllerDep) -> Geometry:
    return controller.geometry


GeometryDep = Annotated[Geometry, Depends(get_geometry)]


async def get_kinematics(request: Request) -> KinematicsAPI:
    kinematics: KinematicsAPI = request.app.state.kinematics
    return kinematics


KinematicsDep = Annotated[KinematicsAPI, Depends(get_kinematics)]

# auto_error=False: a missing header is our 401 (with the WWW-Authenticate challenge), not HTTPBearer's 403.
_bearer = HTTPBearer(
    auto_error=False, description="Required on commands when the daemon has a token configured"
)


async def require_token(
    request: Request, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]
) -> None:
    """Refuse the request with 401 unless the app has no token or the request carries `Bearer <token>`."""
    expected: str | None = request.app.state.token
    if not expected:
        return
    # compare_digest so the comparison time does not tell an attacker how much of a guess was right.
    if credentials is None or not hmac.compare_digest(credentials.credentials.encode(), expected.encode()):
        raise HTTPException(
            status_code=status.HTTP_401_UNAUTHORIZED,
            detail={"error": "unauthorized", "message": "this command needs 'Authorization: Bearer <token>'"},
            headers={"WWW-Authenticate": "Bearer"},
        )
