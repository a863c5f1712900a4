"""One simulated STM32 and one real `hexapod serve` on it, each in a process of its own, and a REST client."""

from __future__ import annotations

import http.client
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from tests.net import free_port

ROOT = Path(__file__).resolve().parents[2]
# The script whose hidden --<name>-child flags start the processes of bench/lib/children.py.
LOOP_SCRIPT = ROOT / "bench" / "loop.py"
# Two goals the default robot reaches easily; alternating between them keeps it moving.
GOALS = ({"x": 10.0, "y": 5.0, "z": 155.0, "roll": 2.0, "pitch": -2.0, "yaw": 4.0},
         {"x": -10.0, "y": -5.0, "z": 150.0, "roll": -2.0, "pitch": 2.0, "yaw": -4.0})
# How long the daemon may take to answer GET /v1/state after it was started (imports, numba's cache, Zenoh).
START_TIMEOUT_S = 30.0


def pct(values: list[float], q: float) -> float:
    """The q-th percentile of `values`; NaN for none (a window with no sample of that kind)."""
    if not values:
        return math.nan
    return float(np.percentile(values, q))


def child_command(*args: str) -> list[str]:
    """argv that starts one of bench/lib/children.py's processes through bench/loop.py's hidden flags."""
    return [sys.executable, str(LOOP_SCRIPT), *args]


def start_sim() -> tuple[subprocess.Popen[str], str]:
    """The simulated MCU in a child process of its own (bench/lib/children.py's `sim_child`), and its URL.

    Raises:
        RuntimeError: it printed no ``socket://`` URL (it failed to start).
    """
    sim = subprocess.Popen(child_command("--sim-child", "127.0.0.1:0"), stdin=subprocess.PIPE,
                           stdout=subprocess.PIPE, text=True, cwd=ROOT)
    assert sim.stdout is not None
    url = sim.stdout.readline().strip()
    if not url.startswith("socket://"):
        sim.kill()
        sim.wait()
        raise RuntimeError(f"simulator did not start: {url!r}")
    return sim, url


class Http:
    """One keep-alive connection to the daemon's REST API; reconnects after an error, and raises it."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)

    def call(self, method: str, path: str, body: dict[str, Any] | None = None) -> tuple[int, Any]:
        """Send one request.

        Args:
            method: ``GET`` or ``POST``.
            path: e.g. ``/v1/state``.
            body: JSON body, if any.

        Returns:
            The status and the decoded JSON body (None if empty).

        Raises:
            OSError, http.client.HTTPException: the request failed (the connection is renewed for the next).
        """
        data = None if body is None else json.dumps(body)
        headers = {} if body is None else {"Content-Type": "application/json"}
        try:
            self.conn.request(method, path, body=data, headers=headers)
            resp = self.conn.getresponse()
        except (OSError, http.client.HTTPException):
            self.conn.close()
            self.conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=10)
            raise
        raw = resp.read()
        return resp.status, json.loads(raw) if raw else None

    def state(self) -> dict[str, Any]:
        """GET /v1/state.

        Raises:
            RuntimeError: the daemon did not answer 200.
        """
        status, state = self.call("GET", "/v1/state")
        if status != 200:
            raise RuntimeError(f"GET /v1/state: {status} {state}")
        result: dict[str, Any] = state
        return result


class Run:
    """The simulator and a daemon at one loop rate, started enabled; a context manager that ends both.

    Args:
        rate: the loop rate, Hz (``--rate``).
        label: names the daemon's log file (kept only if the run fails).
        env: environment variables for the daemon on top of the bench's own (the layout settings).
        config: a configuration file for the daemon (``--config``); the bench's flags override what it sets.
    """

    def __init__(self, rate: int, label: str, env: Mapping[str, str] | None = None,
                 config: Path | None = None) -> None:
        self.rate = rate
        self.env = dict(env or {})
        self.config = config
        safe = "".join(c if c.isalnum() else "-" for c in label)
        self.log_path = Path(f"/tmp/bench-loop-{os.getpid()}-{safe}-{rate}.log")
        self.zenoh_endpoint = f"tcp/127.0.0.1:{free_port()}"

    @property
    def pid(self) -> int:
        """The daemon's pid."""
        return self.daemon.pid

    def __enter__(self) -> Run:
        self.sim, url = start_sim()
        self.port = free_port()
        script = Path(sys.executable).with_name("hexapod")
        # `hexapod serve`; the same entry point through -m when this interpreter has no console script beside it.
        hexapod = [str(script)] if script.exists() else [sys.executable, "-m", "service.cli"]
        self.log = self.log_path.open("w")
        self.daemon = subprocess.Popen(
            [*hexapod, "serve", *(("--config", str(self.config)) if self.config is not None else ()),
             "--link", url, "--rate", str(self.rate), "--http", f"127.0.0.1:{self.port}",
             "--zenoh-listen", self.zenoh_endpoint, "--log-level", "info"],
            stdout=self.log, stderr=subprocess.STDOUT, env=dict(os.environ, **self.env), cwd=ROOT)
        self.http = Http(self.port)
        try:
            self._wait_disabled()
            status, body = self.http.call("POST", "/v1/enable")
            if status >= 300:
                raise RuntimeError(f"enable failed: {status} {body}")
        except BaseException:
            self.__exit__(RuntimeError, None, None)
            raise
        return self

    def _wait_disabled(self) -> None:
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            if self.daemon.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"daemon did not come up; see {self.log_path}")
            try:
                status, state = self.http.call("GET", "/v1/state")
                if status == 200 and state["mode"] == "disabled":
                    return
            except (OSError, http.client.HTTPException, ValueError):
                pass
            time.sleep(0.1)

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        self.daemon.terminate()
        try:
            self.daemon.wait(10)
        except subprocess.TimeoutExpired:
            self.daemon.kill()
            self.daemon.wait(10)
        assert self.sim.stdin is not None
        self.sim.stdin.close()
        try:
            self.sim.wait(10)
        except subprocess.TimeoutExpired:
            self.sim.kill()
            self.sim.wait(10)
        self.log.close()
        if exc_type is None:  # the daemon's log is kept only when something went wrong
            self.log_path.unlink(missing_ok=True)
        else:
            print(f"daemon log kept: {self.log_path}", file=sys.stderr)

    def sim_stats(self) -> dict[str, Any]:
        """The simulator's counters since the previous call (bench/lib/children.py's `sim_child`)."""
        assert self.sim.stdin is not None and self.sim.stdout is not None
        self.sim.stdin.write("stats\n")
        self.sim.stdin.flush()
        result: dict[str, Any] = json.loads(self.sim.stdout.readline())
        return result

    def loop_stats(self) -> dict[str, Any]:
        """The ``loop`` object of GET /v1/state (summarised by the daemon every 0.5 s)."""
        result: dict[str, Any] = self.http.state()["loop"]
        return result

    def log_since(self, position: int) -> str:
        """The daemon's log from byte `position` on (take `self.log_path.stat().st_size` before)."""
        with self.log_path.open() as f:
            f.seek(position)
            return f.read()

    def recover(self) -> None:
        """Clear a latched fault and enable again, so a window goes on after one (which it has counted)."""
        self.http.call("POST", "/v1/reset")
        self.http.call("POST", "/v1/enable")
