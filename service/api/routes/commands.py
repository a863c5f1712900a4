"""Endpoints that change what the robot does. With a token configured, each needs `Authorization: Bearer`."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, status

from service.api.deps import ApiDep, require_token
from service.api.routes._responses import answers
from service.api.schemas import (
    CommandError,
    GoalAcceptedOut,
    GoalRefused,
    GoalRequest,
    GoalTooFastError,
    LimitError,
    ModeOut,
    ValidationErrorOut,
)

__all__ = ["router"]

router = APIRouter(
    tags=["commands"],
    dependencies=[Depends(require_token)],
    responses=answers(400, 409, 413, 415, 422, 503),
)


async def _mode(api: ApiDep) -> dict[str, Any]:
    return {"mode": (await api.read_state())["mode"]}


@router.post(
    "/v1/goal",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=GoalAcceptedOut,
    summary="Move to a pose; the whole path is checked before anything moves",
    responses={
        422: {
            "model": GoalRefused | GoalTooFastError | ValidationErrorOut | LimitError | CommandError,
            "description": "Path refused (unreachable, drive_limit, singular), too fast for the limits "
            "(too_fast), a goal the planner cannot take (invalid_goal, naming its `field`), or a body that does "
            "not fit the schema (invalid_request: mistyped, out of bounds, missing or unknown fields, each "
            "named in `errors`) or nests too deep or holds too many items (too_deep, too_many_items)",
        }
    },
)
async def post_goal(body: GoalRequest, api: ApiDep) -> dict[str, Any]:
    return await api.submit_goal(body.pose.model_dump(), duration=body.duration, relative=body.relative)


@router.post("/v1/enable", response_model=ModeOut, summary="Power the drives and hold the current pose")
async def post_enable(api: ApiDep) -> dict[str, Any]:
    await api.enable()
    return await _mode(api)


@router.post(
    "/v1/disable",
    response_model=ModeOut,
    summary="Drives off; measured poses keep flowing (the robot becomes a 6-DOF input device)",
)
async def post_disable(api: ApiDep) -> dict[str, Any]:
    await api.disable()
    return await _mode(api)


@router.post(
    "/v1/stop", response_model=ModeOut, summary="Controlled stop at the acceleration limits, then hold"
)
async def post_stop(api: ApiDep) -> dict[str, Any]:
    await api.stop()
    return await _mode(api)


@router.post("/v1/reset", response_model=ModeOut, summary="Clear a latched fault; the drives stay off")
async def post_reset(api: ApiDep) -> dict[str, Any]:
    await api.reset()
    return await _mode(api)
