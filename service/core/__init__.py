"""The control core: the mode machine, the commander, the safety monitor and the link's session, one tick per STATE.

`service.controller.Controller` is its public face; docs/architecture.md ("service.core") maps the modules. The
decisions that keep the robot safe are pure and tested as such: `modes`, `commander`, `safety`, `planning`.
"""

from service.core.commander import Advance, Command, CommandBasis, Commander
from service.core.core import ControlCore
from service.core.modes import TRANSITIONS, IllegalTransition, ModeChange, ModeMachine
from service.core.planning import PlanBasis, Planned, SwitchLead, plan_goal
from service.core.safety import Fault, SafetyMonitor, SafetySettings, Silence, enable_refusal, judge_silence
from service.core.settings import ControllerSettings

__all__ = [
    "TRANSITIONS",
    "Advance",
    "Command",
    "CommandBasis",
    "Commander",
    "ControlCore",
    "ControllerSettings",
    "Fault",
    "IllegalTransition",
    "ModeChange",
    "ModeMachine",
    "PlanBasis",
    "Planned",
    "SafetyMonitor",
    "SafetySettings",
    "Silence",
    "SwitchLead",
    "enable_refusal",
    "judge_silence",
    "plan_goal",
]
