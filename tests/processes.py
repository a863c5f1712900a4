"""The tests' child processes: the address one prints when it listens, and ending one."""

from __future__ import annotations

import select
import subprocess
from collections.abc import Callable
from typing import Any

__all__ = ["end", "printed_address"]


def printed_address(proc: subprocess.Popen[bytes], what: str, timeout: float,
                    log: Callable[[], str]) -> tuple[str, int]:
    """(host, port) of the ``socket://HOST:PORT`` line `proc` prints once it listens; fails naming `what`, with
    `log()` (its stderr), when it prints nothing within `timeout` s or something else."""
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    assert ready, f"{what} printed nothing in {timeout} s; stderr:\n{log()}"
    url = proc.stdout.readline().decode().strip()  # printed whole, once it listens (or EOF: it died)
    assert url.startswith("socket://"), f"{what} printed {url!r}; stderr:\n{log()}"
    host, _, port = url.removeprefix("socket://").rpartition(":")
    return host, int(port)


def end(proc: subprocess.Popen[Any], timeout: float = 10.0) -> None:
    """SIGTERM, and SIGKILL if it has not exited `timeout` s later; reaped either way."""
    if proc.poll() is None:
        proc.terminate()
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
