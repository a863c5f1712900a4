"""`views.state_json`, the per-tick Zenoh sample, is exactly `json.dumps(state_dict(s, full=False))`."""

from __future__ import annotations

import json
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from kinematics import Pose
from service.model import LinkStats, LoopStats, Mode, PoseReading, StateSnapshot
from service.views import state_dict, state_json

# Any float JSON can meet in a sample: signed zeros, subnormals, huge values, NaN and the infinities.
_floats = st.floats(allow_nan=True, allow_infinity=True)
_small = st.floats(min_value=-0.05, max_value=0.05, allow_nan=False)


@st.composite
def _readings(draw: st.DrawFn) -> PoseReading | None:
    if draw(st.booleans()) and draw(st.booleans()):
        return None
    x, y, roll, pitch, yaw = (draw(_small) for _ in range(5))
    pose = Pose.from_xyzrpy(x, y, 0.15 + draw(_small), roll, pitch, yaw)
    return PoseReading(pose, tuple(draw(st.lists(_floats, max_size=7))))


@st.composite
def _snapshots(draw: st.DrawFn) -> StateSnapshot:
    return StateSnapshot(
        robot=draw(st.sampled_from(["default", "alpha", "wé\"ird\\name", ""])),
        stamp=draw(_floats),
        sequence=draw(st.integers(min_value=0, max_value=2**63)),
        mode=draw(st.sampled_from(list(Mode))),
        link=LinkStats(),
        loop=LoopStats(),
        mcu_time_us=draw(st.none() | st.integers(min_value=0, max_value=2**64)),
        measured=draw(_readings()),
        commanded=draw(_readings()),
        tracking_error=draw(st.none() | _floats),
    )


@settings(max_examples=400, deadline=None)
@given(_snapshots())
def test_state_json_is_the_json_of_the_compact_state_dict(snapshot: StateSnapshot) -> None:
    assert state_json(snapshot) == json.dumps(state_dict(snapshot, full=False))


def test_a_reading_reused_from_the_previous_sample_and_a_new_one_give_their_own_text() -> None:
    held = PoseReading(Pose.from_xyzrpy(0.0, 0.0, 0.15, 0.0, 0.0, 0.0), (0.1,) * 6)
    moved = PoseReading(Pose.from_xyzrpy(0.001, 0.0, 0.15, 0.0, 0.0, math.radians(1.0)), (0.2,) * 6)
    samples = []
    for measured, commanded in ((moved, held), (held, held), (None, moved), (held, None)):
        s = StateSnapshot(robot="r", stamp=1.5, sequence=1, mode=Mode.ENABLED, link=LinkStats(), loop=LoopStats(),
                          measured=measured, commanded=commanded, tracking_error=0.01)
        samples.append(state_json(s))
        assert samples[-1] == json.dumps(state_dict(s, full=False))
    assert len(set(samples)) == 4
