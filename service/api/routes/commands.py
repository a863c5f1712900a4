"""Endpoints that change what the robot does. With a token configured, each needs `Authorization: Bearer`."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, status

from service import views
from service.api.deps import ControllerDep, require_token
from service.api.schemas import (
    CommandError,
    GoalAcceptedOut,
    GoalRefused,
    GoalRequest,
    GoalTooFastError,
    ModeOut,
)

__all__ = ["router"]

_REFUSED: dict[int | str, dict[str, Any]] = {
    401: {"model": CommandError, "description": "A token is configured and the request does not carry it"},
    409: {
        "model": CommandError,
        "description": "Not allowed in the current mode (not_enabled, fault_latched, not_connected), or "
        "overtaken by a later command before the MCU confirmed it (superseded)",
    },
}

router = APIRouter(tags=["commands"], dependencies=[Depends(require_token)], responses=_REFUSED)


async def _mode(controller: ControllerDep) -> dict[str, Any]:
    return {"mode": (await controller.read_snapshot()).mode}


@router.post(
    "/v1/goal",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=GoalAcceptedOut,
    summary="Move to a pose; the whole path is checked before anything moves",
    responses={
        422: {
            "model": GoalRefused | GoalTooFastError,
            "description": "Path refused (unreachable, drive_limit, singular), too fast for the limits, "
            "or an invalid body (NaN, infinity, missing or mistyped field — named in `loc`)",
        }
    },
)
async def post_goal(body: GoalRequest, controller: ControllerDep) -> dict[str, Any]:
    pose = views.pose_from_dict(body.pose.model_dump())
    accepted = await controller.submit_goal(pose, duration=body.duration, relative=body.relative)
    return {"id": accepted.id, "duration": accepted.duration}


@router.post("/v1/enable", response_model=ModeOut, summary="Power the drives and hold the current pose")
async def post_enable(controller: ControllerDep) -> dict[str, Any]:
    await controller.enable()
    return await _mode(controller)


@router.post(
    "/v1/disable",
    response_model=ModeOut,
    summary="Drives off; measured poses keep flowing (the robot becomes a 6-DOF input device)",
)
async def post_disable(controller: ControllerDep) -> dict[str, Any]:
    await controller.disable()
    return await _mode(controller)


@router.post(
    "/v1/stop", response_model=ModeOut, summary="Controlled stop at the acceleration limits, then hold"
)
async def post_stop(controller: ControllerDep) -> dict[str, Any]:
    await controller.stop()
    return await _mode(controller)


@router.post("/v1/reset", response_model=ModeOut, summary="Clear a latched fault; the drives stay off")
async def post_reset(controller: ControllerDep) -> dict[str, Any]:
    await controller.reset()
    return await _mode(controller)
