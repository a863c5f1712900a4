"""`hexapod calibrate`: measure each drive's potentiometer against known angles and write the calibration TOML.

Active (drives on, slow, one drive at a time through planned stations) or passive (drives off, a printed jig).
The pure parts: `fit` (least-squares line per drive, and `judge`, the decision to write), `plan` (where each
drive may go), `sweep` (the active procedure as a state machine). The rest does I/O: `connection` (the link and
`HostSession`), `active`, `passive`, `procedure`, `output` (report, file and backup), `cli`.

Only the light names are imported here (`service.cli` imports this package for every subcommand); the rest load on
first use.
"""

from __future__ import annotations

from typing import Any

from service.calibrate.errors import Aborted, CalibrateError, LinkFailed, PortBusy, StartRefused
from service.calibrate.fit import (
    ChannelFit,
    Criteria,
    FitError,
    Problem,
    Station,
    Verdict,
    calibration_from_fits,
    fit_channel,
    judge,
)

__all__ = [
    "Aborted",
    "CalibrateError",
    "ChannelFit",
    "Criteria",
    "FitError",
    "Jig",
    "LinkFailed",
    "McuConnection",
    "PortBusy",
    "Problem",
    "Procedure",
    "StartRefused",
    "Station",
    "Sweep",
    "SweepPlan",
    "SweepSettings",
    "Verdict",
    "calibration_from_fits",
    "fit_channel",
    "judge",
    "plan_sweep",
    "write_calibration",
]

_LAZY = {
    "Jig": "service.calibrate.passive",
    "McuConnection": "service.calibrate.connection",
    "Procedure": "service.calibrate.procedure",
    "Sweep": "service.calibrate.sweep",
    "SweepPlan": "service.calibrate.plan",
    "SweepSettings": "service.calibrate.sweep",
    "plan_sweep": "service.calibrate.plan",
    "write_calibration": "service.calibrate.output",
}


def __getattr__(name: str) -> Any:
    # PEP 562: the planning modules load the compiled kinematics (~0.7 s): only when asked for.
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'service.calibrate' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(module), name)
