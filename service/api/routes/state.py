"""Read-only endpoints: full state, measured pose, geometry, liveness and readiness checks. Never need a token."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException, status

from service import views
from service.api.deps import ControllerDep
from service.api.schemas import (
    CommandError,
    GeometryOut,
    HealthOut,
    NotReadyError,
    PoseReadingOut,
    ReadyOut,
    StateOut,
)
from service.model import Mode, StateSnapshot

__all__ = ["router"]

router = APIRouter(tags=["state"])


@router.get(
    "/v1/state", response_model=StateOut, summary="Everything the controller knows after its last tick"
)
async def get_state(controller: ControllerDep) -> dict[str, Any]:
    return views.state_dict(await controller.read_snapshot(), full=True)


@router.get(
    "/v1/pose",
    response_model=PoseReadingOut,
    summary="The latest measured pose (forward kinematics of the measured drive angles)",
    responses={503: {"model": CommandError, "description": "No measurement yet (e.g. link disconnected)"}},
)
async def get_pose(controller: ControllerDep) -> dict[str, Any]:
    snap = await controller.read_snapshot()
    reading = views.reading_dict(snap.measured)
    if reading is None or snap.fk is None:
        raise HTTPException(
            status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
            detail={
                "error": "no_measurement",
                "message": f"no measured pose yet (mode {snap.mode.value}, "
                f"link {'up' if snap.link.connected else 'down'})",
            },
        )
    fk = views.state_dict(snap, full=True)["fk"]
    return {
        **reading,
        "iterations": fk["iterations"],
        "residual_mm": fk["residual_mm"],
        "stamp": snap.stamp,
        "sequence": snap.sequence,
        "mode": snap.mode,
    }


@router.get(
    "/v1/geometry", response_model=GeometryOut, summary="The robot's geometry in mm/deg and its home pose"
)
async def get_geometry(controller: ControllerDep) -> dict[str, Any]:
    geometry = controller.geometry
    return {**geometry.to_mapping(), "home": views.pose_dict(geometry.home)}


@router.get(
    "/healthz",
    response_model=HealthOut,
    summary="Liveness: 200 while the daemon runs and its control core answers, whatever the mode",
    responses={503: {"model": CommandError, "description": "The control core did not answer (core_unavailable)"}},
)
async def healthz(controller: ControllerDep) -> dict[str, Any]:
    snap = await controller.read_snapshot()
    return {"status": "ok", "mode": snap.mode, "connected": snap.link.connected}


def not_ready_because(snap: StateSnapshot) -> str | None:
    """Why the daemon cannot take commands now (link down, fault latched), or None when it can."""
    reasons = []
    if not snap.link.connected or snap.mode is Mode.DISCONNECTED:
        reasons.append("the link to the MCU is down")
    if snap.fault is not None:
        reasons.append(f"fault latched: {snap.fault.code}: {snap.fault.message} (POST /v1/reset clears it)")
    return "; ".join(reasons) or None


@router.get(
    "/readyz",
    response_model=ReadyOut,
    summary="Readiness: 200 only while the link is up and no fault is latched",
    responses={
        503: {
            "model": NotReadyError | CommandError,
            "description": "Link down or a fault latched (not_ready, naming why), or the control core did not "
            "answer (core_unavailable)",
        }
    },
)
async def readyz(controller: ControllerDep) -> dict[str, Any]:
    snap = await controller.read_snapshot()
    why = not_ready_because(snap)
    if why is not None:
        raise HTTPException(
            status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
            detail={"error": "not_ready", "message": why, "mode": snap.mode.value},
        )
    return {"status": "ready", "mode": snap.mode, "connected": True}
