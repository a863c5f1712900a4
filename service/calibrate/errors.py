"""The errors that end a calibration, under one root; each message is written for the user."""

from __future__ import annotations

__all__ = [
    "EXIT_FAILED", "EXIT_OK", "EXIT_REFUSED", "EXIT_USAGE", "Aborted", "CalibrateError", "LinkFailed", "PortBusy",
    "StartRefused",
]

# `hexapod calibrate`'s exit status: written (or passed, with --dry-run); could not run; bad options; measured and
# refused (nothing written).
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_REFUSED = 0, 1, 2, 3


class CalibrateError(Exception):
    """Root of the errors that end a calibration; the message is for the user."""


class PortBusy(CalibrateError):
    """Another program (the daemon, most likely) has the MCU's port."""


class LinkFailed(CalibrateError):
    """The link could not be opened, the handshake failed, or the MCU did something the calibration cannot go on
    from (a NAK, a reset, a fault, the link lost)."""


class Aborted(CalibrateError):
    """The user said no, quit, or the input ended: nothing was written."""


class StartRefused(CalibrateError):
    """Where the drives are cannot be known well enough to enable them safely."""
