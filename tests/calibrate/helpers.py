"""What the end-to-end calibration tests share: the CLI in a subprocess, its output read with deadlines."""

from __future__ import annotations

import math
import os
import select
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from service.calibration import Calibration
from service.sim import TcpSimulator
from tests.processes import end

HEXAPOD = str(Path(sys.executable).with_name("hexapod"))
ROOT = Path(__file__).resolve().parents[2]

# Pots unlike the shipped calibration's (offsets tens of counts off, gains a few % off), as a real robot's are.
TRUE_TOML = """\
[calibration]
adc_bits = 12
offset = [1905.0, 2190.0, 2030.0, 2085.0, 2010.0, 1898.0]
gain = [13.20, -13.95, 14.10, -13.05, 13.90, -13.31]
"""

# Fast enough for a test, still the real procedure: ramps at 200°/s, 4 stations of 40 readings per drive.
FAST = ["--yes", "--speed", "200", "--points", "4", "--samples", "40", "--settle", "0.1"]


def true_calibration(tmp: Path) -> tuple[Path, Calibration]:
    path = tmp / "true.toml"
    path.write_text(TRUE_TOML)
    return path, Calibration.from_toml(path)


def worst_error_deg(fitted: Calibration, truth: Calibration) -> float:
    """The largest angle error, over the drive limits, of ``fitted`` reading the pots ``truth`` describes."""
    angles = np.radians(np.linspace(-80.0, 80.0, 33))[:, None] * np.ones(6)
    counts = truth.offset + truth.gain * angles  # the pots' exact readings, before noise and rounding
    return float(np.max(np.abs(np.degrees(fitted.angles_from_counts(counts) - angles))))


class LineReader:
    """Lines of a subprocess's stdout, each waited for with a deadline (no thread: select on the pipe)."""

    def __init__(self, proc: subprocess.Popen[bytes]) -> None:
        assert proc.stdout is not None
        self._fd = proc.stdout.fileno()
        self._buffer = b""
        self.lines: list[str] = []

    def next_line(self, timeout: float) -> str | None:
        """The next line (without its newline); None at the end of output. Raises TimeoutError."""
        deadline = time.monotonic() + timeout
        while b"\n" not in self._buffer:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"no line within {timeout} s; so far: {self.lines[-5:]}")
            ready, _, _ = select.select([self._fd], [], [], remaining)
            if not ready:
                continue
            chunk = os.read(self._fd, 4096)
            if not chunk:
                if not self._buffer:
                    return None
                self._buffer += b"\n"
            self._buffer += chunk
        line, self._buffer = self._buffer.split(b"\n", 1)
        text = line.decode()
        self.lines.append(text)
        return text


@contextmanager
def announced(argv: list[str], what: str, *, stderr: int = subprocess.PIPE) -> Iterator[str]:
    """`argv` in a subprocess that first prints where to connect; yields that line, and ends the process after.

    Args:
        argv: the command.
        what: its name, for the failure message.
        stderr: where its stderr goes (a pipe, read for the message if it prints nothing; DEVNULL for a chatty one).
    """
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=stderr, stdin=subprocess.DEVNULL)
    try:
        where = LineReader(proc).next_line(30.0)
        assert where, f"{what} printed nothing: {proc.stderr.read() if proc.stderr else ''!r}"
        yield where
    finally:
        end(proc)
        for pipe in (proc.stdout, proc.stderr):
            if pipe is not None:
                pipe.close()


@contextmanager
def sim_process(*args: str) -> Iterator[str]:
    """`hexapod sim ARGS` in a subprocess; yields where to connect (the line it prints)."""
    with announced([HEXAPOD, "sim", *args], "hexapod sim") as where:
        yield where


def calibrate(*args: str, timeout: float = 100.0) -> subprocess.CompletedProcess[str]:
    """`hexapod calibrate ARGS` to the end, no stdin."""
    return subprocess.run([HEXAPOD, "calibrate", *args], capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL, cwd=ROOT)


def hand_move(sim: TcpSimulator, drive: int, angle_deg: float) -> None:
    """Turn one limp drive of the simulator by hand to ``angle_deg``, as a user holding it against a jig would.

    The simulator has no public knob for this (its drives move only when powered): power the bank, let the one
    drive reach the angle, and let it go limp again, all under the device thread's lock so that no STATE is
    sampled halfway.
    """
    with sim._lock:  # the device's own lock: see the docstring
        bank = sim.mcu.servos
        bank.power(True)
        targets = bank.targets
        targets[drive] = math.radians(angle_deg)
        bank.set_targets(targets)
        bank.step(1.0)
        bank.power(False)
