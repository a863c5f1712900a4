"""Stateless kinematics on the geometry: no token, no effect on the controller, works while disconnected.

Solved where the geometry's solvers are loaded: in the daemon, through `KinematicsAPI` (the HTTP process asks it).
"""

from __future__ import annotations

import math
from typing import Any

from fastapi import APIRouter

from service import views
from service.api.deps import KinematicsDep
from service.api.schemas import (
    CommandError,
    ForwardRequest,
    ForwardResponse,
    InverseRequest,
    InverseResponse,
)

__all__ = ["router"]

# views has no public FK-residual helper outside a snapshot; same factor as views._M_TO_MM.
_M_TO_MM = 1000.0

router = APIRouter(prefix="/v1/kinematics", tags=["kinematics"])


@router.post(
    "/inverse",
    response_model=InverseResponse,
    summary="Drive angles and all 18 joint coordinates for a pose",
    responses={
        422: {"model": CommandError, "description": "Unreachable: names the arms (0-based) and causes"}
    },
)
async def post_inverse(body: InverseRequest, kinematics: KinematicsDep) -> dict[str, Any]:
    solution = await kinematics.inverse_kinematics(views.pose_from_dict(body.pose.model_dump()))
    return {
        "drive_angles": views.degrees(solution.drive_angles),
        "joints": [views.degrees(arm) for arm in solution.joints],
        "iterations": solution.iterations,
    }


@router.post(
    "/forward",
    response_model=ForwardResponse,
    summary="Platform pose for six drive angles (Newton from the seed, default the home pose)",
    responses={422: {"model": CommandError, "description": "Did not converge near the seed (fk_diverged)"}},
)
async def post_forward(body: ForwardRequest, kinematics: KinematicsDep) -> dict[str, Any]:
    seed = None if body.seed is None else views.pose_from_dict(body.seed.model_dump())
    solution = await kinematics.forward_kinematics([math.radians(a) for a in body.drive_angles], seed)
    return {
        "pose": views.pose_dict(solution.pose),
        "iterations": solution.iterations,
        "residual_mm": float(solution.residual) * _M_TO_MM,
    }
