"""The snapshot of the core after a tick: frozen, so readers on other threads can hold one while the next is built.

One is built every tick, so the parts that did not change since the last one are that one's objects again: the
commanded reading while the drives hold (the Zenoh sample then reuses its text, `service.views.state_json`), and the
link's counters, which are read again at most every `LINK_REFRESH_S` while only the frame counts move. A change of
mode, of connection, of the reconnect count or of any error counter builds them at once.
"""

from __future__ import annotations

import time
import weakref
from typing import TYPE_CHECKING

from service.model import GoalInfo, LinkStats, Mode, PoseReading, StateSnapshot

if TYPE_CHECKING:
    from kinematics import Pose
    from protocol import HostSession
    from service.core.core import ControlCore

__all__ = ["LINK_REFRESH_S", "build_snapshot"]

# How stale `LinkStats.frames_rx` / `frames_tx` may be (s): a LinkStats and the session's stats cost a tick more
# than the rest of its snapshot, and the frame counts are only read by people and scrapes.
LINK_REFRESH_S = 0.05


class _Parts:
    """What one core's last snapshot was built from."""

    __slots__ = ("commanded", "commanded_pose", "link", "link_built", "link_key")

    def __init__(self) -> None:
        self.link: LinkStats | None = None
        self.link_key: tuple[object, ...] = ()
        self.link_built = 0.0
        self.commanded: PoseReading | None = None
        self.commanded_pose: Pose | None = None


# The parts of the core built for last (a process has one; another core just starts over): a weak reference, so
# that a closed core is not kept alive, and cheaper to look up every tick than a WeakKeyDictionary.
_last: tuple[weakref.ref[ControlCore], _Parts] | None = None


def _parts_of(core: ControlCore) -> _Parts:
    global _last
    last = _last
    if last is not None and last[0]() is core:
        return last[1]
    parts = _Parts()
    _last = (weakref.ref(core), parts)
    return parts


def _link_stats(core: ControlCore, parts: _Parts, mode: Mode, now: float) -> LinkStats:
    session: HostSession | None = core.session
    link = core.link
    if session is None or link is None:
        key: tuple[object, ...] = (None, core.url, core.reconnects)
        if parts.link is not None and parts.link_key == key:
            return parts.link
        link_stats = LinkStats(connected=False, port=core.url, reconnects=core.reconnects)
    else:
        connected = link.is_open and mode is not Mode.DISCONNECTED
        key = (session, connected, core.url, core.reconnects, session.mishaps)
        if parts.link is not None and parts.link_key == key and now - parts.link_built < LINK_REFRESH_S:
            return parts.link
        st = session.stats
        link_stats = LinkStats(
            connected=connected,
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
    parts.link, parts.link_key, parts.link_built = link_stats, key, now
    return link_stats


def _commanded(core: ControlCore, parts: _Parts) -> PoseReading:
    commander = core.commander
    pose = commander.pose
    angles = tuple(commander.angles.tolist())
    last = parts.commanded
    # Holding, the commander keeps its pose object and sends the same angles again.
    if last is not None and parts.commanded_pose is pose and last.drive_angles == angles:
        return last
    reading = PoseReading(pose, angles)
    parts.commanded, parts.commanded_pose = reading, pose
    return reading


def build_snapshot(core: ControlCore) -> StateSnapshot:
    """The core's state now, reusing the previous snapshot's parts that have not changed (see the module)."""
    parts = _parts_of(core)
    now = time.monotonic()
    mode = core.modes.mode
    enabled = core.modes.enabled
    commander = core.commander
    commanded = goal = None
    if enabled and commander.active:
        commanded = _commanded(core, parts)
    if core.goal is not None and commander.trajectory is not None:
        goal = GoalInfo(core.goal[0], core.goal[1], commander.trajectory.duration, commander.progress())
    return StateSnapshot(
        robot=core.robot,
        stamp=time.time(),
        sequence=core.sequence,
        mode=mode,
        link=_link_stats(core, parts, mode, now),
        loop=core.recorder.stats(now),
        mcu_time_us=core.mcu_time_us,
        measured=core.measured,
        fk=core.fk,
        commanded=commanded,
        goal=goal,
        tracking_error=core.safety.error if enabled else None,
        fault=core.fault,
    )
