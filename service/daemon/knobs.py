"""The daemon's environment knobs: where the control core and the REST API run, its CPU and its priority.

Knobs for measuring (bench/loop.py compares the layouts) and for deployment overrides, not settings: the
configuration file holds the settings (`loop.core_cpu`, `loop.realtime_priority`), and docs/performance.md says
why the defaults are what they are. A bad value is a ValueError naming the variable, before anything starts.
"""

from __future__ import annotations

import os

__all__ = [
    "CORE_ENV",
    "CPU_ENV",
    "DEFAULT_SWITCH_INTERVAL_MS",
    "FIFO_ENV",
    "HTTP_ENV",
    "SWITCH_INTERVAL_ENV",
    "core_cpu",
    "core_fifo_priority",
    "core_layout",
    "http_in_process",
]

# Where the control core runs: "thread" (its own thread and event loop, the default) or "loop" (the HTTP server's
# event loop). A knob for measuring (bench/loop.py compares both), not a setting: docs/performance.md says why.
CORE_ENV = "HEXAPOD_CONTROL_CORE"
# How long a thread holding the GIL may keep it while another waits. CPython's 5 ms default would let the HTTP thread
# hold a STATE for five 1 kHz periods; at 0.5 ms the core's wait is bounded at half a period (docs/performance.md).
SWITCH_INTERVAL_ENV = "HEXAPOD_SWITCH_INTERVAL_MS"
DEFAULT_SWITCH_INTERVAL_MS = 0.5
# SCHED_FIFO priority (1-99) for the core's thread; unset: normal scheduling. Needs CAP_SYS_NICE.
FIFO_ENV = "HEXAPOD_CORE_FIFO_PRIORITY"
# CPU for the core's thread and the main thread; unset: the configuration's loop.core_cpu.
CPU_ENV = "HEXAPOD_CORE_CPU"
# Where the REST API runs: "process" (its own, the default) or "inline" (this process's main event loop).
# Like CORE_ENV, a knob for bench/loop.py's comparison.
HTTP_ENV = "HEXAPOD_HTTP"


def core_layout() -> tuple[bool, float | None]:
    """(own thread?, GIL switch interval in s or None to leave it) from the environment; bad values are errors."""
    core = os.environ.get(CORE_ENV, "thread")
    if core not in ("thread", "loop"):
        raise ValueError(f"{CORE_ENV} must be 'thread' or 'loop', got {core!r}")
    raw = os.environ.get(SWITCH_INTERVAL_ENV)
    if raw is None:
        return core == "thread", DEFAULT_SWITCH_INTERVAL_MS / 1000.0 if core == "thread" else None
    try:
        ms = float(raw)
    except ValueError:
        raise ValueError(f"{SWITCH_INTERVAL_ENV} must be a number of milliseconds, got {raw!r}") from None
    if not 0 < ms <= 100:
        raise ValueError(f"{SWITCH_INTERVAL_ENV} must be in (0, 100] ms, got {ms:g}")
    return core == "thread", ms / 1000.0


def http_in_process() -> bool:
    """True if the REST API runs in a process of its own (HEXAPOD_HTTP, default "process")."""
    where = os.environ.get(HTTP_ENV, "process")
    if where not in ("process", "inline"):
        raise ValueError(f"{HTTP_ENV} must be 'process' or 'inline', got {where!r}")
    return where == "process"


def core_cpu(configured: int) -> int | None:
    """The CPU to pin the core's and the main thread to (HEXAPOD_CORE_CPU, else `configured`), None for none."""
    raw = os.environ.get(CPU_ENV)
    if raw is None:
        return configured if configured >= 0 else None
    try:
        cpu = int(raw)
    except ValueError:
        raise ValueError(f"{CPU_ENV} must be a CPU number, got {raw!r}") from None
    if cpu < 0:
        raise ValueError(f"{CPU_ENV} must be a CPU number (0 or more), got {cpu}")
    return cpu


def core_fifo_priority() -> int | None:
    raw = os.environ.get(FIFO_ENV)
    if raw is None:
        return None
    try:
        priority = int(raw)
    except ValueError:
        raise ValueError(f"{FIFO_ENV} must be an integer 1-99, got {raw!r}") from None
    if not 1 <= priority <= 99:
        raise ValueError(f"{FIFO_ENV} must be in 1-99, got {priority}")
    return priority
