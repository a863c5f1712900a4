"""The daemon's REST API: `create_app(controller, token=...)` builds a FastAPI app around a controller.

The routes run on plain data (`RestAPI`, `service.api.contract`), so that the daemon's HTTP process imports
neither numpy nor the kinematics; a `Controller` in the same process is reached through `service.daemon.LocalAPI`.
This package is what the HTTP process runs; the daemon's side of their channel is `service.daemon`.
`create_app` is loaded on first use: the daemon imports this package for its channel to the HTTP process and must
not load FastAPI, which only the HTTP process runs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from service.api.contract import ControllerAPI, Refusal, RestAPI

if TYPE_CHECKING:
    from service.api.app import create_app

__all__ = ["ControllerAPI", "Refusal", "RestAPI", "create_app"]


def __getattr__(name: str) -> Any:
    if name == "create_app":
        from service.api.app import create_app

        return create_app
    raise AttributeError(f"module 'service.api' has no attribute {name!r}")
