"""`hexapod ...` with one fault injected into the real daemon, for tests/deploy/test_serve.py.

Run as ``python patched_serve.py serve --link ...``: the arguments go to `service.cli.main` unchanged.
Environment variables choose the fault:

HEXAPOD_TEST_STALL_FILE=PATH
    While PATH exists, the controller's STATE handler blocks in `time.sleep`: the control loop is stuck
    inside a tick, as with a blocking call, a deadlock or a runaway computation, and since the tick runs on
    the event loop, everything on that loop is stuck with it. Remove PATH and the tick completes.
HEXAPOD_TEST_WEDGE_CLOSE=1
    `Controller.close()` never returns, as with a serial write that hangs: the clean stop cannot finish, so
    only a second SIGINT (or systemd's SIGKILL after TimeoutStopSec) ends the process.
"""

from __future__ import annotations

import asyncio
import os
import sys
import time
from pathlib import Path
from typing import Any

from service import controller
from service.cli import main
from service.core import core


def _install_stall(flag: Path) -> None:
    tick = core.ControlCore._tick

    def stalling_tick(self: core.ControlCore, event: Any, *args: float, **kw: bool) -> None:
        while flag.exists():
            time.sleep(0.01)
        tick(self, event, *args, **kw)

    core.ControlCore._tick = stalling_tick  # type: ignore[method-assign]


def _install_wedged_close() -> None:
    async def wedged_close(self: controller.Controller) -> None:
        await asyncio.Event().wait()

    controller.Controller.close = wedged_close  # type: ignore[method-assign]


if __name__ == "__main__":
    if stall := os.environ.get("HEXAPOD_TEST_STALL_FILE"):
        _install_stall(Path(stall))
    if os.environ.get("HEXAPOD_TEST_WEDGE_CLOSE") == "1":
        _install_wedged_close()
    sys.exit(main(sys.argv[1:]))
