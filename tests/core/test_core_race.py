"""Commands racing each other within one MCU tick, in memory (tests/core/harness.py): enable, disable, enable
again and a goal, then past the first enable's confirmation timeout the robot is still enabled and moving. The old
controller turned the drives off there ("MCU did not confirm ENABLE"): the first enable's timeout acted on the
second enable's drives.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from kinematics import Geometry, Pose
from protocol import Enable
from service.model import ControllerError, EventKind, Mode, Superseded
from tests.core.harness import SETTINGS, CoreHarness, setpoint_violations

HOME = Geometry.default().home
TIMEOUT_TICKS = round(SETTINGS.handshake_timeout * SETTINGS.rate_hz)
GOAL = Pose.from_xyzrpy(HOME.position[0] + 0.006, HOME.position[1], HOME.position[2] + 0.004, 0.0,
                        math.radians(3), 0.0)


@pytest.mark.parametrize(("before_disable", "before_enable"), [(0, 0), (0, 1), (1, 0), (1, 1), (2, 0)])
def test_enable_disable_enable_and_a_goal_stay_enabled_past_the_first_enables_timeout(
        before_disable: int, before_enable: int) -> None:
    """Ticks between the commands: 0 is all within one MCU tick (the MCU gets ENABLE, DISABLE, ENABLE together);
    after 2 the first ENABLE is confirmed before the disable."""
    h = CoreHarness()
    try:
        h.connect()
        first = h.start("enable")
        h.pump(before_disable)
        h.start("disable")
        h.pump(before_enable)
        second = h.start("enable")
        accepted = h.submit(h.plan(GOAL))
        assert accepted is not None and h.core.modes.mode is Mode.MOVING
        h.pump(2 * TIMEOUT_TICKS)  # well past the first enable's confirmation timeout
        first_outcome = first.task.exception()
        assert first_outcome is None or isinstance(first_outcome, Superseded)
        assert second.task.done() and second.task.exception() is None
        assert "MCU did not confirm ENABLE" not in h.mode_reasons()
        assert h.faults() == []
        assert h.core.modes.enabled and h.mcu.enabled
        h.pump_until(lambda: h.core.modes.mode is Mode.ENABLED, 100, "the goal to end")
        finished = [r.event.data for r in h.events if r.event.kind is EventKind.GOAL_FINISHED]
        assert finished == [{"id": accepted.id, "result": "arrived"}]
        assert np.allclose(h.core.commander.pose.xyzrpy(), GOAL.xyzrpy(), atol=1e-9)
        assert setpoint_violations(h.written, h.core.geometry, h.period) == []
    finally:
        h.close()


def test_a_state_from_before_the_disable_does_not_confirm_the_next_enable() -> None:
    """Frames take a tick to reach the host. Enabled and confirmed, then disable and enable again, the second
    ENABLE lost: the STATE still on the wire shows the drives on, but from before the DISABLE. Taken for the
    second enable's confirmation, the next STATE (drives off) would read as the MCU turning off by itself
    (`mcu_disabled`); it must be what it is, an ENABLE the MCU never confirmed."""
    h = CoreHarness()
    try:
        h.wire.up_delay = 1
        h.connect()
        assert h.finish(h.start("enable")) is None and h.mcu.enabled
        h.pump(3)
        h.start("disable")
        h.wire.block = lambda message: isinstance(message, Enable)
        second = h.start("enable")
        exc = h.finish(second, max_ticks=TIMEOUT_TICKS + 3)
        assert isinstance(exc, ControllerError) and "did not confirm ENABLE" in str(exc)
        assert h.faults() == []
        assert h.core.modes.mode is Mode.DISABLED and not h.mcu.enabled
    finally:
        h.close()
