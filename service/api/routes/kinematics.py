"""Stateless kinematics on the geometry: no effect on the controller, works while disconnected.

Solved where the geometry's solvers are loaded: in the daemon, through `KinematicsAPI` (the HTTP process asks it),
which answers with the body in mm/deg. Each request is one bounded solve (six numbers in, a fixed number of Newton
iterations at most), and at most `SolveSlots.slots` are in flight at once, so a flood of them is answered 503
``busy`` rather than queued in the daemon ahead of everyone else's requests.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request

from service.api.deps import ApiDep
from service.api.limits import SolveSlots
from service.api.routes._responses import answers
from service.schemas import (
    CommandError,
    ForwardRequest,
    ForwardResponse,
    InverseRequest,
    InverseResponse,
    LimitError,
    ValidationErrorOut,
)

__all__ = ["router"]

router = APIRouter(
    prefix="/v1/kinematics", tags=["kinematics"], responses=answers(400, 413, 415, 422, 503)
)


def _slots(request: Request) -> SolveSlots:
    # One per app, made on its first solve (on the server's loop, where its semaphore is used).
    slots: SolveSlots | None = getattr(request.app.state, "solve_slots", None)
    if slots is None:
        slots = request.app.state.solve_slots = SolveSlots()
    return slots


@router.post(
    "/inverse",
    response_model=InverseResponse,
    summary="Drive angles and all 18 joint coordinates for a pose",
    responses={
        422: {
            "model": CommandError | ValidationErrorOut | LimitError,
            "description": "Unreachable (names the arms, 0-based, and causes), or a body that does not fit the "
            "schema (invalid_request, too_deep, too_many_items)",
        }
    },
)
async def post_inverse(body: InverseRequest, api: ApiDep, request: Request) -> dict[str, Any]:
    async with _slots(request).held():
        return await api.inverse_kinematics(body.pose.model_dump())


@router.post(
    "/forward",
    response_model=ForwardResponse,
    summary="Platform pose for six drive angles (Newton from the seed, default the home pose)",
    responses={
        422: {
            "model": CommandError | ValidationErrorOut | LimitError,
            "description": "Did not converge near the seed (fk_diverged), or a body that does not fit the schema "
            "(invalid_request, too_deep, too_many_items)",
        }
    },
)
async def post_forward(body: ForwardRequest, api: ApiDep, request: Request) -> dict[str, Any]:
    async with _slots(request).held():
        seed = None if body.seed is None else body.seed.model_dump()
        return await api.forward_kinematics(body.drive_angles, seed)
