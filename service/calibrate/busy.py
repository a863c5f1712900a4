"""Who else has a serial device open: calibration must have the MCU to itself.

Two hosts on one tty split the bytes between them, and the daemon would answer STATEs with its own SETPOINTs
while the calibration moves the drives. pyserial opens ports without a lock (and the daemon does not ask for
one), so the only reliable witness is the kernel's table of open files: ``/proc/PID/fd``. A pty's slave is also
held by whoever owns its master (the simulator keeps its slave open on purpose), so for a pty the owner of the
master (``/proc/PID/fdinfo``'s ``tty-index``) is not counted. Where there is no ``/proc``, nothing is found.
"""

from __future__ import annotations

import contextlib
import os
import stat
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Holder", "holders_of"]

_PTS_MAJORS = range(136, 144)  # Unix98 pty slaves (Documentation/admin-guide/devices.txt)


@dataclass(frozen=True, slots=True)
class Holder:
    """A process that has the device open: its pid and command line (may be empty if it went away)."""

    pid: int
    command: str


def _command(pid_dir: Path) -> str:
    try:
        raw = (pid_dir / "cmdline").read_bytes()
    except OSError:
        return ""
    return " ".join(part.decode(errors="replace") for part in raw.split(b"\0") if part)


def _holds_pty_master(pid_dir: Path, index: int) -> bool:
    """Whether the process has /dev/ptmx open for pty number ``index``."""
    fd_dir = pid_dir / "fd"
    with contextlib.suppress(OSError):
        for fd in os.listdir(fd_dir):
            with contextlib.suppress(OSError):
                if os.readlink(fd_dir / fd) not in ("/dev/ptmx", "/dev/pts/ptmx"):
                    continue
                for line in (pid_dir / "fdinfo" / fd).read_text().splitlines():
                    key, _, value = line.partition(":")
                    if key.strip() == "tty-index" and value.strip() == str(index):
                        return True
    return False


def holders_of(device: str, *, proc: Path = Path("/proc")) -> list[Holder]:
    """The other processes that have ``device`` open (this one excluded; for a pty, its master's owner too).

    Args:
        device: a character device path (``/dev/ttyACM0``, a pty's ``/dev/pts/N``).
        proc: where procfs is mounted.

    Returns:
        The holders, by pid; empty when none, when ``device`` is no character device, or without procfs.
    """
    try:
        st = os.stat(device)
    except OSError:
        return []
    if not stat.S_ISCHR(st.st_mode) or not proc.is_dir():
        return []
    rdev = st.st_rdev
    pty_index = os.minor(rdev) + 256 * (os.major(rdev) - 136) if os.major(rdev) in _PTS_MAJORS else None
    found: list[Holder] = []
    me = os.getpid()
    with contextlib.suppress(OSError):
        for entry in os.scandir(proc):
            if not entry.name.isdigit() or int(entry.name) == me:
                continue
            pid_dir = Path(entry.path)
            if not _has_open(pid_dir, rdev):
                continue
            if pty_index is not None and _holds_pty_master(pid_dir, pty_index):
                continue
            found.append(Holder(int(entry.name), _command(pid_dir)))
    return sorted(found, key=lambda h: h.pid)


def _has_open(pid_dir: Path, rdev: int) -> bool:
    fd_dir = pid_dir / "fd"
    try:
        fds = os.listdir(fd_dir)
    except OSError:  # another user's process, or gone
        return False
    for fd in fds:
        try:
            st = os.stat(fd_dir / fd)
        except OSError:
            continue
        if stat.S_ISCHR(st.st_mode) and st.st_rdev == rdev:
            return True
    return False
