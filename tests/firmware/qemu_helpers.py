"""Helpers of the STM32 firmware tests: the Debian tools they need, the firmware build, and QEMU running it.

A missing tool skips the test that needs it and names the Debian package to install (`.ci/run` installs them).
"""

from __future__ import annotations

import contextlib
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import pytest

from protocol import PROTOCOL_VERSION, Decoder, Encoder, Hello, HelloReply
from tests.net import free_port
from tests.processes import end

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware"
BUILD = FIRMWARE / "build"

GCC = "arm-none-eabi-gcc"
QEMU = "qemu-system-arm"
# QEMU's TCP serial: nodelay, or every small frame waits for Nagle (a 32-byte round trip took ~44 ms without).
SERIAL = "tcp:127.0.0.1:{port},server=on,wait=off,nodelay=on"


def require_cross_toolchain() -> None:
    """Skip unless arm-none-eabi-gcc and newlib's nano specs are installed, naming the missing package."""
    if shutil.which(GCC) is None:
        pytest.skip(f"{GCC} not found: apt-get install --no-install-recommends gcc-arm-none-eabi")
    # gcc answers with the bare name when it finds no such file in its search path.
    specs = subprocess.run([GCC, "-print-file-name=nano.specs"], capture_output=True, text=True, check=False)
    if not Path(specs.stdout.strip()).is_absolute():
        pytest.skip("newlib for arm-none-eabi not found: apt-get install --no-install-recommends "
                    "libnewlib-arm-none-eabi")


def require_qemu() -> None:
    """Skip unless qemu-system-arm is installed."""
    if shutil.which(QEMU) is None:
        pytest.skip(f"{QEMU} not found: apt-get install --no-install-recommends qemu-system-arm")


def build(target: str) -> str:
    """Build one firmware target with its own Makefile, as a user would.

    Args:
        target: a target of firmware/Makefile (stm32f103, qemu)

    Returns:
        what make printed (the size report among it)

    Raises:
        AssertionError: the build failed; the message carries make's output
    """
    done = subprocess.run(["make", "-C", str(FIRMWARE), target], capture_output=True, text=True, check=False,
                          timeout=300)
    assert done.returncode == 0, f"make -C firmware {target} failed:\n{done.stdout}\n{done.stderr}"
    return done.stdout


@dataclass
class QemuBoard:
    """The QEMU build running on the stm32vldiscovery machine, its USART1 on a loopback TCP port."""

    proc: subprocess.Popen[bytes]
    port: int
    log: IO[bytes]

    def stderr(self) -> str:
        """What QEMU wrote to stderr so far, for failure messages."""
        self.log.seek(0)
        return self.log.read().decode(errors="replace")

    @property
    def url(self) -> str:
        """The daemon's --link for this board."""
        return f"socket://127.0.0.1:{self.port}"

    def hello(self, timeout_s: float = 30.0) -> HelloReply:
        """Say HELLO until the firmware answers, then hang up (QEMU's serial takes one client at a time).

        Bytes sent before the firmware has enabled its USART are lost, so one HELLO is not enough right after
        QEMU starts. The probe leaves the firmware SYNCED; the next host's HELLO starts a new session anyway.

        Args:
            timeout_s: how long to keep trying

        Returns:
            the firmware's HELLO_REPLY

        Raises:
            AssertionError: no reply within timeout_s, or QEMU exited
        """
        encoder, decoder = Encoder(), Decoder()
        deadline = time.monotonic() + timeout_s
        seq = 0
        while time.monotonic() < deadline:
            assert self.proc.poll() is None, f"QEMU exited with {self.proc.returncode}: {self.stderr()}"
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=1.0) as s:
                    s.settimeout(0.2)
                    for _ in range(25):
                        s.sendall(b"\x00" + encoder.encode(Hello(*PROTOCOL_VERSION), seq))
                        seq = (seq + 1) & 0xFFFF
                        with contextlib.suppress(TimeoutError):
                            decoder.feed(s.recv(4096))
                        for frame in decoder:
                            if isinstance(frame.message, HelloReply):
                                return frame.message
            except OSError:
                time.sleep(0.1)
        raise AssertionError(f"the QEMU firmware did not answer HELLO within {timeout_s:.0f} s")


@contextlib.contextmanager
def qemu_board(elf: Path) -> Iterator[QemuBoard]:
    """Run elf in QEMU until the block ends; the process is always ended and reaped.

    Args:
        elf: firmware/build/qemu/hexapod-fw.elf

    Yields:
        the running board
    """
    port = free_port()
    with tempfile.TemporaryFile() as log:
        proc = subprocess.Popen(
            [QEMU, "-M", "stm32vldiscovery", "-nographic", "-monitor", "none", "-kernel", str(elf),
             "-serial", SERIAL.format(port=port)],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=log,
        )
        try:
            yield QemuBoard(proc, port, log)
        finally:
            end(proc)
