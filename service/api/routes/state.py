"""Read-only endpoints: full state, measured pose, geometry, liveness and readiness checks.

With tokens configured, `create_app` has those of `router` ask for the observe token; `probes` stay open.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException, Request, status

from service.api.contract import State
from service.api.deps import ApiDep
from service.api.routes._responses import ANSWERS, answers
from service.schemas import (
    CommandError,
    GeometryOut,
    HealthOut,
    NotReadyError,
    PoseReadingOut,
    ReadyOut,
    StateOut,
)

__all__ = ["not_ready_because", "probes", "router"]

router = APIRouter(tags=["state"], responses=answers(400, 413))
# The liveness and readiness probes, apart: they answer without a token (systemd, a load balancer or a
# monitor asks them with no secret), where `create_app` has the rest of `router` need the observe token.
probes = APIRouter(tags=["state"], responses=answers(400, 413))


@router.get(
    "/v1/state",
    response_model=StateOut,
    summary="Everything the controller knows after its last tick",
    responses={503: ANSWERS[503]},
)
async def get_state(api: ApiDep, request: Request) -> State:
    # The warnings are the HTTP side's own (its access settings), not the control core's snapshot.
    return {**await api.read_state(), "warnings": list(request.app.state.access.warnings)}


@router.get(
    "/v1/pose",
    response_model=PoseReadingOut,
    summary="The latest measured pose (forward kinematics of the measured drive angles)",
    responses={503: {"model": CommandError, "description": "No measurement yet (e.g. link disconnected)"}},
)
async def get_pose(api: ApiDep) -> dict[str, Any]:
    state = await api.read_state()
    reading, fk = state["measured"], state["fk"]
    if reading is None or fk is None:
        raise HTTPException(
            status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
            detail={
                "error": "no_measurement",
                "message": f"no measured pose yet (mode {state['mode']}, "
                f"link {'up' if state['link']['connected'] else 'down'})",
            },
        )
    return {
        **reading,
        "iterations": fk["iterations"],
        "residual_mm": fk["residual_mm"],
        "stamp": state["stamp"],
        "sequence": state["sequence"],
        "mode": state["mode"],
    }


@router.get(
    "/v1/geometry", response_model=GeometryOut, summary="The robot's geometry in mm/deg and its home pose"
)
async def get_geometry(api: ApiDep) -> dict[str, Any]:
    return dict(api.geometry)


@probes.get(
    "/healthz",
    response_model=HealthOut,
    summary="Liveness: 200 while the daemon runs and its control core answers, whatever the mode",
    responses={503: {"model": CommandError, "description": "The control core did not answer (core_unavailable)"}},
)
async def healthz(api: ApiDep) -> dict[str, Any]:
    state = await api.read_state()
    return {"status": "ok", "mode": state["mode"], "connected": state["link"]["connected"]}


def not_ready_because(state: State) -> str | None:
    """Why the daemon cannot take commands now (link down, fault latched), or None when it can.

    Args:
        state: as GET /v1/state returns it.
    """
    reasons = []
    if not state["link"]["connected"] or state["mode"] == "disconnected":
        reasons.append("the link to the MCU is down")
    if (fault := state["fault"]) is not None:
        reasons.append(f"fault latched: {fault['code']}: {fault['message']} (POST /v1/reset clears it)")
    return "; ".join(reasons) or None


@probes.get(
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
async def readyz(api: ApiDep) -> dict[str, Any]:
    state = await api.read_state()
    why = not_ready_because(state)
    if why is not None:
        raise HTTPException(
            status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
            detail={"error": "not_ready", "message": why, "mode": state["mode"]},
        )
    return {"status": "ready", "mode": state["mode"], "connected": True}
