"""The firmware's cmocka unit tests (firmware/tests), plain and under AddressSanitizer + UBSan, from `make test`."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from tests.firmware.conftest import FIRMWARE, need_tool


def _have_cmocka() -> bool:
    return any(Path(d, "cmocka.h").exists() for d in ("/usr/include", "/usr/local/include"))


def test_the_c_unit_tests_pass_plain_and_under_sanitizers() -> None:
    need_tool("make", "make")
    need_tool("cc", "gcc")
    if not _have_cmocka():
        pytest.skip("cmocka.h not found: install the Debian package libcmocka-dev (apt-get install libcmocka-dev)")
    done = subprocess.run(["make", "-C", str(FIRMWARE), "test"], capture_output=True, text=True, timeout=900)
    output = done.stdout + done.stderr
    assert done.returncode == 0, f"make -C firmware test failed:\n{output[-6000:]}"
    # Both builds ran every test program, and each program reported its tests passed.
    runs = re.findall(r"^== (test(?:-san)?)/(\w+)$", done.stdout, re.M)
    programs = sorted(p.stem for p in (FIRMWARE / "tests").glob("test_*.c"))
    assert sorted(runs) == sorted([(kind, p) for kind in ("test", "test-san") for p in programs]), output[-3000:]
    # cmocka reports on stderr
    assert len(re.findall(r"\[  PASSED  \] \d+ test\(s\)\.", output)) == len(runs), output[-3000:]
    assert "FAILED" not in output
