"""`hexapod serve` as a test runs it: a process of its own, its REST API on loopback, its log in a file.

`serve` starts it and returns once `/v1/state` shows it connected (disabled, with a measured pose), or fails the test
naming the exit code or the timeout, with the log; `stop` ends it (SIGTERM, then SIGKILL after 20 s).
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from tests.net import free_port
from tests.processes import end

__all__ = ["START_TIMEOUT_S", "Served", "serve", "stop"]

START_TIMEOUT_S = 60.0  # a loaded 2-core CI box imports scipy, zenoh and fastapi (twice, one per process) slowly


@dataclass
class Served:
    """A running `hexapod serve`: `url` is its REST API (``http://127.0.0.1:PORT``); `token`, if set, is sent."""

    proc: subprocess.Popen[bytes]
    url: str
    log: Path
    token: str | None = None

    def request(self, method: str, path: str, body: dict[str, Any] | None = None) -> tuple[int, Any]:
        """One call of the REST API: (status, parsed body), errors included."""
        data = None if body is None else json.dumps(body).encode()
        headers = {"Content-Type": "application/json"}
        if self.token:
            headers["Authorization"] = f"Bearer {self.token}"
        req = urllib.request.Request(self.url + path, data=data, method=method, headers=headers)
        try:
            with urllib.request.urlopen(req, timeout=20) as resp:
                return resp.status, json.loads(resp.read())
        except urllib.error.HTTPError as exc:
            return exc.code, json.loads(exc.read())

    def state(self) -> dict[str, Any]:
        status, body = self.request("GET", "/v1/state")
        assert status == 200, body
        return dict(body)

    def wait(self, check: Callable[[dict[str, Any]], bool], what: str, timeout: float = 20.0) -> dict[str, Any]:
        """Poll /v1/state until ``check(state)``; fail naming ``what`` after ``timeout`` s (generous)."""
        deadline = time.monotonic() + timeout
        while True:
            state = self.state()
            if check(state):
                return state
            if time.monotonic() > deadline:
                pytest.fail(f"timed out after {timeout} s waiting for {what}; last state mode {state['mode']}, "
                            f"fault {state['fault']}")
            time.sleep(0.05)

    def logs(self) -> str:
        return self.log.read_text(errors="replace")


def serve(folder: Path, args: Sequence[str], *, config: str = "", name: str = "serve",
          token: str | None = None) -> Served:
    """Start ``python -m service.cli serve --config FOLDER/NAME.toml --http 127.0.0.1:PORT ARGS`` (`config` is the
    file's text, the log goes to FOLDER/NAME.log) and return it once it is connected: disabled, with a pose."""
    config_file, log = folder / f"{name}.toml", folder / f"{name}.log"
    config_file.write_text(config)
    http_port = free_port()
    argv = [sys.executable, "-m", "service.cli", "serve", "--config", str(config_file),
            "--http", f"127.0.0.1:{http_port}", *args]
    with log.open("wb") as stream:
        proc = subprocess.Popen(argv, stdout=stream, stderr=subprocess.STDOUT)
    served = Served(proc, f"http://127.0.0.1:{http_port}", log, token)
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        if proc.poll() is not None:
            pytest.fail(f"hexapod serve ({name}) exited with {proc.returncode}:\n{served.logs()}")
        with contextlib.suppress(urllib.error.URLError, ConnectionError):
            status, state = served.request("GET", "/v1/state")
            if status == 200 and state["mode"] == "disabled" and state["measured"] is not None:
                return served
        if time.monotonic() > deadline:
            stop(served)
            pytest.fail(f"hexapod serve ({name}) not ready after {START_TIMEOUT_S} s:\n{served.logs()}")
        time.sleep(0.1)


def stop(served: Served) -> None:
    """End it: SIGTERM (the daemon turns the drives off and closes), SIGKILL if it has not gone after 20 s."""
    end(served.proc, timeout=20)
