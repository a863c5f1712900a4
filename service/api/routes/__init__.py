"""The API's routers, one module per concern: reading state, commanding the robot, stateless kinematics."""

from service.api.routes import commands, kinematics, state

__all__ = ["commands", "kinematics", "state"]
