"""The Zenoh side of the daemon: state samples, events, a latest-state queryable per robot; `hexapod watch`.

Keys, namespaced by robot name so that two daemons on one network never mix:

- ``hexapod/<robot>/state``: JSON of ``views.state_dict(snapshot, full=False)`` every Nth tick; a query on the
  same key is answered with ``views.state_dict(latest, full=True)``.
- ``hexapod/<robot>/events``: JSON of ``views.event_dict(robot, event)``, every event.
"""

from typing import TYPE_CHECKING, Any

from service.bus._config import (
    DEFAULT_ENDPOINT,
    check_robot_name,
    events_key,
    open_session,
    state_key,
    zenoh_config,
)
from service.bus._errors import BusConfigError, BusError, InvalidRobotName, SessionOpenError
from service.bus._watch import add_parser, format_event, format_sample, run

if TYPE_CHECKING:
    from service.bus._bus import BusStats, StateBus, StateSource, attach

# The publishing side imports the snapshot views and with them the compiled kinematics (~0.7 s): loaded on first
# use, so that `hexapod watch` and the other client commands start at once.
_LAZY = frozenset({"BusStats", "StateBus", "StateSource", "attach"})


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from service.bus import _bus

        return getattr(_bus, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "DEFAULT_ENDPOINT",
    "BusConfigError",
    "BusError",
    "BusStats",
    "InvalidRobotName",
    "SessionOpenError",
    "StateBus",
    "StateSource",
    "add_parser",
    "attach",
    "check_robot_name",
    "events_key",
    "format_event",
    "format_sample",
    "open_session",
    "run",
    "state_key",
    "zenoh_config",
]
