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

`Daemon` and `run_daemon` are loaded on first use: an app in one process with its controller (tests) imports this
package for `LocalAPI`, and needs none of what the daemon's lifetime loads (Zenoh, the simulator, sd_notify); nor
does the type check of `service.api`, which reaches `LocalAPI` too.
"""

from __future__ import annotations

import importlib
from typing import Any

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


def __getattr__(name: str) -> Any:
    if name in ("Daemon", "run_daemon"):
        # By name: a type check that reaches `LocalAPI` does not walk the daemon's lifetime either.
        return getattr(importlib.import_module("service.daemon.lifecycle"), name)
    raise AttributeError(f"module 'service.daemon' has no attribute {name!r}")
