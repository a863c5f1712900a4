"""When the core reads the link in batches: while nothing moves. Pure: no asyncio, no clock.

Waking the core's thread costs more than the tick it serves: on the VM the benchmarks run on, a holding tick at
500 Hz was ~300 µs of CPU, of which the tick's own work, run back to back with others, is ~45 µs; the rest is the
wake-up (the syscalls, the scheduler, caches gone cold in the 2 ms between ticks). While the robot holds still, is
disabled or is in fault, the STATEs need checking but not answering one by one: the holding SETPOINT is the same
every tick, and the MCU's watchdog needs one only every `watchdog_ms`. So the core then stops reading for
`batch_ticks` periods and takes the STATEs that came meanwhile in one read. Every one of them is decoded and checked
as before (calibration, the tracking error, the MCU's flags), at most one batch late; the newest is answered with the
holding SETPOINT, which feeds the watchdog; the measured state is made from the newest.

Reading is at once again, per STATE, as soon as any of these holds: a goal is in force or scheduled (every STATE is
answered with its own SETPOINT), a command is given (it resumes reading before it does anything), a confirmation
is awaited (an ENABLE's, a CLEAR_FAULT's) or the handshake is in progress.
"""

from __future__ import annotations

import math

from service.model import Mode

__all__ = ["Pacer", "batch_ticks", "reads_in_batches"]

# The modes whose SETPOINT, if any, is the same from tick to tick. MOVING answers every STATE with a new one, and
# DISCONNECTED has no link to read.
_STILL = frozenset({Mode.ENABLED, Mode.DISABLED, Mode.FAULT})


def batch_ticks(idle_read: float, period: float, state_every: int, watchdog: float, stale: float) -> int:
    """STATE periods per read while nothing moves (1: every STATE as it comes).

    `idle_read` (s) asked for, but never longer than the measured state's own period (`state_every` ticks: the
    state is made from the newest STATE of a batch, so it stays as fresh as `state_rate_hz` says), never more than
    a quarter of the `watchdog` (s: the newest STATE's SETPOINT is what feeds it, and a host stall must still fit
    beside a batch) and never more than half the `stale` bound (s: the stale-MCU timer finds a STATE read within
    it, not bytes waiting, and an MCU gone silent is noticed at most a batch later).
    """
    if idle_read <= 0 or period <= 0 or state_every <= 1:
        return 1
    ticks = min(idle_read, watchdog / 4, stale / 2) / period
    return max(1, min(math.floor(ticks + 1e-9), state_every))


def reads_in_batches(mode: Mode, *, moving: bool, awaiting: bool) -> bool:
    """May the core stop reading for a batch now? Only still modes, with no trajectory in force or scheduled
    (`moving`) and nothing awaited from the MCU (`awaiting`: a handshake, an ENABLE's or a CLEAR_FAULT's
    confirmation)."""
    return mode in _STILL and not moving and not awaiting


class Pacer:
    """When the core reads again after it paused: one read every batch, phase-locked, whatever each read took (a
    batch that ends early, a command resuming the reading, only moves it on).

    Args:
        batch_ticks: STATE periods per read while nothing moves (`batch_ticks`; 1: never paused).
        period: s, the control period.
    """

    def __init__(self, batch_ticks: int, period: float) -> None:
        self.batch_ticks = batch_ticks
        self.interval = batch_ticks * period
        self._next_read = 0.0
        self._paused = False

    def pause(self, now: float) -> float:
        """Reading pauses at `now` (the loop's clock, s): when to read again."""
        due = self._next_read + self.interval
        self._next_read = due if due > now else now + self.interval
        self._paused = True
        return self._next_read

    def batch(self) -> bool:
        """Whether the chunk being read now was held back by a pause (its arrival time says nothing of the
        link's jitter); the next one is not, unless reading pauses again."""
        paused, self._paused = self._paused, False
        return paused
