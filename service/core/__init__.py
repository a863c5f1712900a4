"""The control core: the mode machine, the commander, the safety monitor, the command decider and the link's
session, one tick per STATE.

`service.controller.Controller` is its public face; docs/architecture.md ("service.core") maps the modules. The
decisions that keep the robot safe are pure and tested as such: `modes`, `commander`, `safety`, `decider`,
`pacing`, `planning`. This package's own import loads only them (no asyncio, no serial, no threads: a test holds
it to that), so that a decision module can be imported, and reasoned about, alone; the I/O half (`core`,
`commands`, `supervisor`, `liveness`, `runner`) is imported from its modules.
"""

from service.core.commander import Advance, Command, CommandBasis, Commander
from service.core.decider import CommandDecider
from service.core.modes import TRANSITIONS, IllegalTransition, ModeChange, ModeMachine
from service.core.planning import PlanBasis, Planned, SwitchLead, plan_goal
from service.core.safety import Fault, SafetyMonitor, SafetySettings, Silence, enable_refusal, judge_silence
from service.core.settings import ControllerSettings

__all__ = [
    "TRANSITIONS",
    "Advance",
    "Command",
    "CommandBasis",
    "CommandDecider",
    "Commander",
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
