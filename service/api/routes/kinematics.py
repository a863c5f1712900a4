"""Stateless kinematics on the geometry: no token, no effect on the controller, works while disconnected.

Solved where the geometry's solvers are loaded: in the daemon, through `KinematicsAPI` (the HTTP process asks it),
which answers with the body in mm/deg.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from service.api.deps import ApiDep
from service.api.schemas import (
    CommandError,
    ForwardRequest,
    ForwardResponse,
    InverseRequest,
    InverseResponse,
)

__all__ = ["router"]

router = APIRouter(prefix="/v1/kinematics", tags=["kinematics"])


@router.post(
    "/inverse",
    response_model=InverseResponse,
    summary="Drive angles and all 18 joint coordinates for a pose",
    responses={
        422: {"model": CommandError, "description": "Unreachable: names the arms (0-based) and causes"}
    },
)
async def post_inverse(body: InverseRequest, api: ApiDep) -> dict[str, Any]:
    return await api.inverse_kinematics(body.pose.model_dump())


@router.post(
    "/forward",
    response_model=ForwardResponse,
    summary="Platform pose for six drive angles (Newton from the seed, default the home pose)",
    responses={422: {"model": CommandError, "description": "Did not converge near the seed (fk_diverged)"}},
)
async def post_forward(body: ForwardRequest, api: ApiDep) -> dict[str, Any]:
    return await api.forward_kinematics(body.drive_angles, None if body.seed is None else body.seed.model_dump())
