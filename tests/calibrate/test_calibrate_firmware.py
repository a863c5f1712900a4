"""`hexapod calibrate` against the C firmware's host build: its simulated pots set by flags, recovered within 0.2°."""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from service.calibration import Calibration
from tests.calibrate.helpers import FAST, ROOT, announced, calibrate, true_calibration, worst_error_deg

FIRMWARE = ROOT / "firmware"


@pytest.fixture(scope="module")
def firmware(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The host firmware, built into a folder of this module's own (a build in firmware/build/ by someone else,
    running at the same time, is not disturbed and does not disturb this one)."""
    if not (FIRMWARE / "Makefile").is_file():
        pytest.skip("firmware/Makefile is not there (the firmware is built by `make -C firmware host`)")
    if shutil.which("make") is None:
        pytest.skip("make is missing: apt-get install --no-install-recommends make")
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip("no C compiler: apt-get install --no-install-recommends gcc")
    build = tmp_path_factory.mktemp("fw-build")
    result = subprocess.run(["make", "-C", str(FIRMWARE), "host", f"BUILD={build}"], capture_output=True,
                            text=True, timeout=300, stdin=subprocess.DEVNULL)
    if "No rule to make target" in result.stderr:
        pytest.skip(f"firmware/Makefile has no host target yet: {result.stderr.strip()}")
    assert result.returncode == 0, result.stdout + result.stderr
    exe = build / "host" / "hexapod-fw"
    assert exe.is_file(), f"make -C firmware host built no {exe}"
    return exe


@contextmanager
def firmware_process(exe: Path, *args: str) -> Iterator[str]:
    with announced([str(exe), *args], "hexapod-fw", stderr=subprocess.DEVNULL) as where:
        assert where.startswith("socket://"), f"hexapod-fw printed {where!r}"
        yield where


def test_active_calibration_recovers_the_host_firmwares_pots(firmware: Path, tmp_path: Path) -> None:
    _, truth = true_calibration(tmp_path)
    offsets = ",".join(f"{v:g}" for v in truth.offset)
    gains = ",".join(f"{v:.4f}" for v in truth.to_mapping()["gain"])  # counts per degree, as the flag wants
    out = tmp_path / "calibration.toml"
    with firmware_process(firmware, "--listen", "127.0.0.1:0", "--offset", offsets, "--gain", gains,
                          "--seed", "11") as url:
        # At the daemon's 500 Hz: the firmware's late-tick excuse used to trip its watchdog here though
        # SETPOINTs kept coming (fixed in hx_core_poll; firmware/tests/test_session.c has the case).
        result = calibrate("--link", url, "--output", str(out), *FAST, "--rate", "500")

    assert result.returncode == 0, result.stdout + result.stderr
    assert "all checks passed" in result.stdout
    assert worst_error_deg(Calibration.from_toml(out), truth) <= 0.2
