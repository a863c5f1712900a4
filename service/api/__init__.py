"""The daemon's REST API: `create_app(controller, token=...)` builds a FastAPI app around a controller."""

from service.api.app import create_app
from service.api.deps import ControllerAPI

__all__ = ["ControllerAPI", "create_app"]
