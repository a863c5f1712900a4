"""`hexapod serve`, the daemon: its lifetime, the parts it builds, and its side of the REST API's process.

One module per job:

- `service.daemon.lifecycle`: `Daemon` (start the parts, run, stop them drives first; signals, SIGHUP reload)
  and `run_daemon`;
- `service.daemon.knobs`: the environment knobs (where the core and the REST API run, CPU, SCHED_FIFO);
- `service.daemon.parts`: the controller and its geometry, calibration, limits and settings from the config;
- `service.daemon.http_process`: `HttpProcess`, the REST API's process: spawn, answer calls, ping, restart, end;
- `service.daemon.local`: the answers, `LocalAPI` and the declared commands (`service.commands`) run on the
  controller, SI inside, plain data out (also the app's in one process, ``HEXAPOD_HTTP=inline``);
- `service.daemon.refusals`: which `Refusal` each of the controller's, planner's and kinematics' errors is.

Nothing here is imported by the HTTP process (`service.api`): these modules load numpy and the kinematics. The
daemon loads no FastAPI, Starlette or uvicorn either, except for ``HEXAPOD_HTTP=inline``.
"""

from __future__ import annotations

from service.daemon.http_process import HttpProcess
from service.daemon.knobs import (
    CORE_ENV,
    CPU_ENV,
    FIFO_ENV,
    HTTP_ENV,
    SWITCH_INTERVAL_ENV,
    core_cpu,
    core_fifo_priority,
    core_layout,
    http_in_process,
)
from service.daemon.lifecycle import Daemon, run_daemon
from service.daemon.local import CoreAPI, EventLog, LocalAPI, answers, encode_state
from service.daemon.parts import build_controller, limits_from_config, load_parts, settings_from_config

__all__ = [
    "CORE_ENV",
    "CPU_ENV",
    "FIFO_ENV",
    "HTTP_ENV",
    "SWITCH_INTERVAL_ENV",
    "CoreAPI",
    "Daemon",
    "EventLog",
    "HttpProcess",
    "LocalAPI",
    "answers",
    "build_controller",
    "core_cpu",
    "core_fifo_priority",
    "core_layout",
    "encode_state",
    "http_in_process",
    "limits_from_config",
    "load_parts",
    "run_daemon",
    "settings_from_config",
]
