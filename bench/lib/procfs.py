"""What /proc says about a process: its CPU time, its memory, its children (Linux only)."""

from __future__ import annotations

import os
from pathlib import Path

PROC = Path("/proc")
_CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """utime + stime of the whole process, in seconds: every thread's, those that have exited included.

    Raises:
        OSError: the process is gone (or /proc is not there).
    """
    text = (PROC / str(pid) / "stat").read_text()
    # The command name (field 2) is in parentheses and may hold spaces or ')': split after the last one.
    fields = text[text.rindex(")") + 2:].split()
    # fields[0] is field 3 (state), so utime (14) and stime (15) are at 11 and 12.
    return (int(fields[11]) + int(fields[12])) / _CLOCK_TICKS


def _status_kib(pid: int, name: str, file: str = "status") -> int:
    for line in (PROC / str(pid) / file).read_text().splitlines():
        key, _, value = line.partition(":")
        if key == name:
            return int(value.split()[0])
    raise OSError(f"no {name} in /proc/{pid}/{file}")


def rss_kib(pid: int) -> int:
    """VmRSS, KiB: the resident pages, shared ones (libraries, numba's LLVM) counted in full.

    Raises:
        OSError: the process is gone or has no VmRSS line (a zombie).
    """
    return _status_kib(pid, "VmRSS")


def pss_kib(pid: int) -> int:
    """Pss from smaps_rollup, KiB: each shared page divided between the processes that map it.

    Raises:
        OSError: the process is gone or the kernel has no smaps_rollup.
    """
    return _status_kib(pid, "Pss", "smaps_rollup")


def children(pid: int) -> list[int]:
    """The pids of `pid`'s children, from every one of its threads (a child belongs to the thread that forked it).

    Returns:
        The pids, in no particular order; empty if the process is gone.
    """
    found: set[int] = set()
    try:
        tasks = list((PROC / str(pid) / "task").iterdir())
    except OSError:
        return []
    for task in tasks:
        try:
            found.update(int(p) for p in (task / "children").read_text().split())
        except OSError:
            continue  # the thread exited meanwhile
    return sorted(found)


def cmdline(pid: int) -> list[str]:
    """The process's argv; empty if it is gone."""
    try:
        return (PROC / str(pid) / "cmdline").read_bytes().decode(errors="replace").split("\0")[:-1]
    except OSError:
        return []


def child_running(pid: int, module: str) -> int | None:
    """The pid of `pid`'s child started as ``python -m <module>``, or None if there is none right now."""
    for child in children(pid):
        argv = cmdline(child)
        if "-m" in argv and module in argv:
            return child
    return None
