"""Tell systemd how the daemon is doing: the sd_notify datagram protocol, in a few lines of our own.

systemd hands a `Type=notify` service the address of a datagram socket in `$NOTIFY_SOCKET`; the service
sends newline-separated `KEY=value` assignments to it (`READY=1`, `STATUS=...`, `WATCHDOG=1`, `STOPPING=1`).
A name that starts with '@' is in Linux's abstract socket namespace: the '@' stands for a leading NUL byte.

The watchdog contract. `WatchdogSec=` in the unit makes systemd kill and restart the daemon when no
`WATCHDOG=1` arrives within that time. A ping proves only that *something* in the process still runs, so the
daemon must send it from the control loop's own health check, never from an independent timer or thread:
when the control loop stalls (a blocked call, a deadlock, a runaway computation) the pings stop with it, and
systemd restarts a daemon that no longer controls the robot. Ping at half of `watchdog_interval()` or more
often.

Outside systemd (no `$NOTIFY_SOCKET`) every call is a no-op. A failing send never raises into the caller: the
daemon's job is to drive the robot, not to report on it, so the first failure is logged and later ones are
silent until a send succeeds again.

A send never blocks either. The calls come from the control loop's event loop, and a datagram send to a receiver
whose queue is full (a busy PID 1; Linux queues only `net.unix.max_dgram_qlen` = 10 datagrams by default) would
wait until it reads. A dropped ping costs nothing while the next ones get through; a blocked control loop stops
the SETPOINTs and trips the MCU's watchdog.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Mapping

__all__ = ["Notifier", "watchdog_interval"]

_log = logging.getLogger(__name__)


def _socket_address(name: str) -> str | bytes:
    if name.startswith("@"):
        # Abstract namespace: no file on disk; the kernel keys it by the bytes after the leading NUL.
        return b"\0" + name[1:].encode()
    return name


class Notifier:
    """Sends sd_notify messages to one socket, or does nothing when there is none.

    Args:
        address: the value of `$NOTIFY_SOCKET` (a path, or '@name' for an abstract socket); None or '' makes
            every call a no-op.
    """

    def __init__(self, address: str | None) -> None:
        self._address: str | bytes | None = _socket_address(address) if address else None
        self._sock: socket.socket | None = None
        self._failing = False

    @classmethod
    def from_environment(cls, environ: Mapping[str, str] | None = None) -> Notifier:
        """A notifier for `$NOTIFY_SOCKET` (from `environ`, default `os.environ`)."""
        env = os.environ if environ is None else environ
        return cls(env.get("NOTIFY_SOCKET"))

    @property
    def enabled(self) -> bool:
        """True when there is a socket to send to."""
        return self._address is not None

    def notify(self, **fields: str | int) -> bool:
        """Send `KEY=value` lines, e.g. `notify(READY=1, STATUS="connected")`.

        Returns:
            True if the datagram was sent, False when disabled or when the send failed or would have blocked
            (logged once).
        """
        if self._address is None or not fields:
            return False
        lines = []
        for key, value in fields.items():
            # A newline inside a value would start a new assignment that the caller never meant to send.
            text = str(value).replace("\n", " ")
            lines.append(f"{key}={text}")
        payload = "\n".join(lines).encode()
        try:
            if self._sock is None:
                self._sock = socket.socket(
                    socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC | socket.SOCK_NONBLOCK
                )
            self._sock.sendto(payload, self._address)
        except OSError as exc:
            if not self._failing:
                _log.warning(
                    "sd_notify to %r failed: %s (further failures are not logged)", self._address, exc
                )
            self._failing = True
            self._drop_socket()
            return False
        if self._failing:
            _log.info("sd_notify works again")
            self._failing = False
        return True

    def ready(self, status: str | None = None) -> bool:
        """Tell systemd start-up is finished (`READY=1`); systemd waits for this before `active (running)`."""
        if status is None:
            return self.notify(READY=1)
        return self.notify(READY=1, STATUS=status)

    def status(self, text: str) -> bool:
        """Set the one-line status that `systemctl status` shows."""
        return self.notify(STATUS=text)

    def watchdog(self) -> bool:
        """Ping the service watchdog; call it from the control loop's health check only (module docstring)."""
        return self.notify(WATCHDOG=1)

    def stopping(self, status: str | None = None) -> bool:
        """Tell systemd a clean shutdown has begun, so a slow stop is not mistaken for a hang."""
        if status is None:
            return self.notify(STOPPING=1)
        return self.notify(STOPPING=1, STATUS=status)

    def close(self) -> None:
        """Release the socket; later calls open a new one."""
        self._drop_socket()

    def _drop_socket(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> Notifier:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def watchdog_interval(environ: Mapping[str, str] | None = None, pid: int | None = None) -> float | None:
    """The watchdog timeout systemd expects pings within, in seconds, or None when there is no watchdog.

    Reads `$WATCHDOG_USEC` (microseconds). If `$WATCHDOG_PID` is set it must name this process (`pid`, default
    `os.getpid()`): the variables are inherited by children, which must not think the watchdog is theirs.
    A malformed or non-positive value counts as no watchdog, with a warning.
    """
    env = os.environ if environ is None else environ
    usec_text = env.get("WATCHDOG_USEC")
    if not usec_text:
        return None
    pid_text = env.get("WATCHDOG_PID")
    if pid_text:
        own = os.getpid() if pid is None else pid
        try:
            if int(pid_text) != own:
                return None
        except ValueError:
            _log.warning("ignoring the watchdog: WATCHDOG_PID=%r is not a process id", pid_text)
            return None
    try:
        usec = int(usec_text)
    except ValueError:
        _log.warning("ignoring the watchdog: WATCHDOG_USEC=%r is not an integer", usec_text)
        return None
    if usec <= 0:
        _log.warning("ignoring the watchdog: WATCHDOG_USEC=%r is not positive", usec_text)
        return None
    return usec / 1_000_000
