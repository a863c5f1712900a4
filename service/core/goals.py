"""The goal in force and what is said of it: accepted, replaced, finished (with how), and how long its first
SETPOINT took to leave after the request. Every goal accepted ends with exactly one `goal_finished` or
`goal_replaced` event: REST and Zenoh clients wait for one.
"""

from __future__ import annotations

import logging
import uuid

from kinematics import Pose
from service.core.listeners import Listeners
from service.model import EventKind

__all__ = ["Goals"]

log = logging.getLogger("service.controller")


class Goals:
    """The goal in force (its id and target), its events, and the latency of the last one."""

    def __init__(self, listeners: Listeners) -> None:
        self.listeners = listeners
        self.current: tuple[str, Pose] | None = None
        self.last_latency: tuple[float, float] | None = None  # (request → first SETPOINT, planning), s
        self._timing: tuple[float, float] | None = None  # (request, planning) of a goal whose switch is ahead

    @property
    def target(self) -> Pose | None:
        return None if self.current is None else self.current[1]

    def accept(self, target: Pose, duration: float, *, requested: float, planning: float,
               sent: float | None) -> str:
        """A new goal is in force (the one before it, if any, is replaced by it); its id.

        Args:
            target, duration: the goal's.
            requested: `perf_counter()` of its request; `planning`: s its plan took.
            sent: `perf_counter()` its first SETPOINT went out at, from rest; None: it comes at the goal's switch,
                ahead (`first_setpoint` times it then).
        """
        goal_id = uuid.uuid4().hex[:12]
        if self.current is not None:
            self.listeners.emit(EventKind.GOAL_REPLACED, id=self.current[0], by=goal_id)
        self.current = (goal_id, target)
        self.listeners.emit(EventKind.GOAL_ACCEPTED, id=goal_id, pose=target, duration=duration)
        self._timing = (requested, planning)
        if sent is not None:
            self._timed(sent, took_over=False)
        return goal_id

    def finish(self, result: str) -> None:
        """The goal in force, if any, ends with `result` (arrived, stopped, disabled, fault, link lost)."""
        if self.current is not None:
            goal_id, _ = self.current
            self.current = None
            self.listeners.emit(EventKind.GOAL_FINISHED, id=goal_id, result=result)

    def first_setpoint(self, sent: float) -> None:
        """A goal's switch took over with a SETPOINT that went out at `sent` (`perf_counter`)."""
        if self._timing is not None:
            self._timed(sent, took_over=True)

    def _timed(self, sent: float, *, took_over: bool) -> None:
        timing, self._timing = self._timing, None
        assert timing is not None
        requested, planning = timing
        self.last_latency = (sent - requested, planning)
        # The benchmark reads this line: goal latency is request → first SETPOINT of the new path; for a goal
        # that replaced a moving one, that SETPOINT comes at the switch planned ahead.
        log.info("goal: first SETPOINT %.2f ms after the request (planning %.2f ms%s)", self.last_latency[0] * 1e3,
                 planning * 1e3, ", replacing a moving goal" if took_over else "")
