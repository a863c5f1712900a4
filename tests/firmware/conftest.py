"""Fixtures of the firmware tests: the build (make -C firmware), and the host firmware as a child process.

Where a tool is missing the tests skip and name the Debian package that brings it, as `.ci/run` installs them.
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from tests.processes import end, printed_address

FIRMWARE = Path(__file__).resolve().parents[2] / "firmware"
HOST_FW = FIRMWARE / "build" / "host" / "hexapod-fw"
CORE_LIB = FIRMWARE / "build" / "lib" / "libhexapod-core.so"
START_S = 30.0  # a loaded 2-core box


def need_tool(command: str, package: str) -> None:
    """Skip unless `command` is on PATH, naming the Debian package to install."""
    if shutil.which(command) is None:
        pytest.skip(f"{command} not found: install the Debian package {package} (apt-get install {package})")


def make(*targets: str) -> None:
    """Run make in firmware/, failing the test with make's output if the build fails."""
    need_tool("make", "make")
    need_tool("cc", "gcc")
    done = subprocess.run(["make", "-C", str(FIRMWARE), *targets], capture_output=True, text=True, timeout=600)
    what = f"make -C firmware {' '.join(targets)}"
    assert done.returncode == 0, f"{what} failed:\n{done.stdout[-4000:]}\n{done.stderr[-4000:]}"


@pytest.fixture(scope="session")
def host_firmware_built() -> Path:
    """firmware/build/host/hexapod-fw, built once per session."""
    make("host")
    return HOST_FW


@pytest.fixture(scope="session")
def core_library() -> Path:
    """firmware/build/lib/libhexapod-core.so (the core with the recording board), built once per session."""
    make("lib")
    return CORE_LIB


@pytest.fixture
def host_firmware(host_firmware_built: Path, tmp_path: Path) -> Iterator[Callable[..., tuple[str, int]]]:
    """Start `hexapod-fw --listen 127.0.0.1:0 ARGS...`; returns (host, port). Its stderr goes to tmp_path/fw.log.

    Stopped with SIGTERM (SIGKILL after 10 s) when the test ends.
    """
    procs: list[subprocess.Popen[bytes]] = []

    def start(*args: str) -> tuple[str, int]:
        log = (tmp_path / "fw.log").open("ab")
        proc = subprocess.Popen(
            [str(host_firmware_built), "--listen", "127.0.0.1:0", *args],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=log,
        )
        log.close()
        procs.append(proc)
        return printed_address(proc, "hexapod-fw", START_S, lambda: fw_log(tmp_path))

    yield start
    for proc in procs:
        end(proc)
        if proc.stdout is not None:
            proc.stdout.close()


def fw_log(tmp_path: Path) -> str:
    """What the host firmware wrote on stderr (its drive events, with CLOCK_MONOTONIC times)."""
    path = tmp_path / "fw.log"
    return path.read_text() if path.exists() else ""
