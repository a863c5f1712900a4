"""The first goal is as quick as any: what planning loads once (scipy's rotations) is loaded when the controller
starts, not at the first goal. In a fresh process, since any test may have imported scipy already."""

from __future__ import annotations

import subprocess
import sys

SCRIPT = r"""
import asyncio, sys
from kinematics import Geometry
from service.calibration import Calibration
from service.controller import Controller
from service.trajectory import MotionLimits

async def main():
    controller = Controller("socket://127.0.0.1:9", geometry=Geometry.default(), calibration=Calibration.default(),
                            limits=MotionLimits())
    before = "scipy.spatial.transform" in sys.modules
    await controller.start()
    after = "scipy.spatial.transform" in sys.modules
    await controller.close()
    print(before, after)

asyncio.run(main())
"""


def test_the_controller_loads_what_planning_needs_when_it_starts() -> None:
    result = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["False", "True"], result.stdout + result.stderr
