"""The snapshot of the core after a tick: frozen, so readers on other threads can hold one while the next is built."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from service.model import GoalInfo, LinkStats, PoseReading, StateSnapshot

if TYPE_CHECKING:
    from service.core.core import ControlCore

__all__ = ["build_snapshot"]


def build_snapshot(core: ControlCore) -> StateSnapshot:
    session, link = core.session, core.link
    mode = core.modes.mode
    if session is None or link is None:
        link_stats = LinkStats(connected=False, port=core.url, reconnects=core.reconnects)
    else:
        st = session.stats
        link_stats = LinkStats(
            connected=link.is_open and mode.value != "disconnected",
            port=core.url,
            frames_rx=st.frames_rx,
            frames_tx=st.frames_tx,
            crc_errors=st.crc_errors,
            framing_errors=st.framing_errors,
            dropped_bytes=st.dropped_bytes,
            naks=st.naks,
            reconnects=core.reconnects,
            stale_frames=st.stale_frames,
        )
    commander = core.commander
    commanded = goal = None
    if core.modes.enabled and commander.active:
        commanded = PoseReading(commander.pose, tuple(commander.angles.tolist()))
    if core.goal is not None and commander.trajectory is not None:
        goal = GoalInfo(core.goal[0], core.goal[1], commander.trajectory.duration, commander.progress())
    return StateSnapshot(
        robot=core.robot,
        stamp=time.time(),
        sequence=core.sequence,
        mode=mode,
        link=link_stats,
        loop=core.recorder.stats(time.monotonic()),
        mcu_time_us=core.mcu_time_us,
        measured=core.measured,
        fk=core.fk,
        commanded=commanded,
        goal=goal,
        tracking_error=core.safety.error if core.modes.enabled else None,
        fault=core.fault,
    )
