"""Control-loop timing of `hexapod serve` against the simulated STM32, idle and under HTTP load.

Three processes per run, so no GIL is shared between them: the simulated STM32 (the same `TcpSimulator` that
`hexapod sim --listen` runs, here with counters the bench can read over stdin/stdout), the daemon
(`hexapod serve --link socket://... --http ... --zenoh-listen ...`) and, for the loaded half, a load generator
sending `GET /v1/state` on a fixed schedule. For each loop rate and each control-core layout the daemon runs once:
an idle window, then a window with the HTTP load; the loaded figures are also given as ratios to the idle ones
(the baseline measured in the same run). During both windows the robot moves: a goal from rest, a second goal
that replaces it 40 % of the way, wait for arrival, again; so every tick runs IK as well as FK, and each pair gives
a goal-latency sample of each kind.

Figures:
  - rate: STATE frames handled per second (daemon) and the MCU timer's own rate.
  - response latency, STATE received → SETPOINT written, in the daemon (its loop statistics, sliding windows read
    every 1.5 s and merged: worst p99, largest max); and the round trip the MCU sees, STATE sent → SETPOINT
    received, over every tick of the window.
  - missed: MCU ticks that went out without a fresh SETPOINT since the previous one (counted by the simulated MCU
    while its drives were enabled; ticks the simulator itself sent back to back, waking late, are counted apart),
    gaps in the MCU timestamps seen by the daemon, compute overruns. The simulator runs under SCHED_FIFO where
    allowed, as a hardware timer is not preempted.
  - the host's floor, measured alone just before each run (the baseline for the missed ticks): a process under
    SCHED_FIFO that only wakes up every period, counting its wake-ups more than half a period late and the periods
    it lost (woke more than a period late).
  - the daemon's own answers later than half a period and than a period (STATE received → SETPOINT written, from
    its /metrics histogram before and after the window), to tell its misses from the simulator's and the wire's.
  - compute per tick (STATE received → snapshot built, FK and IK included).
  - goal latency: POST /v1/goal request → first SETPOINT of the new path (logged by the controller with the planning
    time it contains), and the HTTP round trip of the POST. For a goal that replaces a moving one, that SETPOINT
    comes at the switch the plan chose ahead (the old path runs on until then), reported apart.

    python bench/loop.py [--quick] [--seconds S] [--rates 500,1000] [--cores thread+fifo,thread+fifo+inline,...]

Layouts: `thread` is the daemon's default (the core on its own thread and event loop, GIL switch interval 0.5 ms,
the REST API in a process of its own), `+fifo` adds SCHED_FIFO for the core's thread (HEXAPOD_CORE_FIFO_PRIORITY;
needs CAP_SYS_NICE or an RLIMIT_RTPRIO), `+pin` pins the core's thread and the main thread, which plans goals, to
the last CPU (HEXAPOD_CORE_CPU, the setting loop.core_cpu), `+inline` serves HTTP on the daemon's main event loop
instead of in its own process (HEXAPOD_HTTP=inline, the layout before), `loop` puts the core on the main event loop
with CPython's default 5 ms switch interval (`loop+inline`: the core and HTTP on one event loop, the first layout).
"""

from __future__ import annotations

import argparse
import http.client
import json
import math
import os
import re
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from prometheus_client.parser import text_string_to_metric_families

ROOT = Path(__file__).resolve().parent.parent
# The checkout first on sys.path, for tests.net (shared with the test suite); bench/ off it, where
# `python bench/loop.py` puts it and bench/protocol.py would shadow the package (`make bench` runs with -P).
if sys.path and Path(sys.path[0]).resolve() == ROOT / "bench":
    sys.path.pop(0)
sys.path.insert(0, str(ROOT))

from service.loopstats import WINDOW_TICKS  # noqa: E402
from tests.net import free_port  # noqa: E402

HTTP_LOAD_HZ = 200.0
DEFAULT_LAYOUTS = "thread+fifo+pin,thread+fifo,thread+fifo+inline,thread,loop+inline"
LOAD_THREADS = 4
# Two goals the default robot reaches easily; alternating between them keeps it moving.
GOALS = ({"x": 10.0, "y": 5.0, "z": 155.0, "roll": 2.0, "pitch": -2.0, "yaw": 4.0},
         {"x": -10.0, "y": -5.0, "z": 150.0, "roll": -2.0, "pitch": 2.0, "yaw": -4.0})
GOAL_LINE = re.compile(r"first SETPOINT ([0-9.]+) ms after the request \(planning ([0-9.]+) ms\)")
REPLACED_LINE = re.compile(r"first SETPOINT ([0-9.]+) ms after the request \(planning [0-9.]+ ms, replacing a moving")
# Every other goal is sent this far into the one before (a fraction of its duration), replacing it while it moves.
REPLACE_AT = 0.4


# ---------------------------------------------------------------------------------------------- child: simulator

def sim_child(listen: str) -> int:
    """The simulated MCU on TCP; answers each 'stats' line on stdin with one JSON line of counters since the last."""
    from protocol import Setpoint
    from service.sim import TcpSimulator

    host, _, port = listen.rpartition(":")
    sim = TcpSimulator(host, int(port), seed=0)
    mcu = sim.mcu
    state_fn, handle_fn = mcu.state, mcu.handle
    lock = threading.Lock()
    acc: dict[str, Any] = {"enabled_ticks": 0, "stale_ticks": 0, "burst_ticks": 0, "setpoints": 0, "rtt": []}
    fresh = [True]
    waiting: list[float] = []  # send times of the STATEs no SETPOINT has followed yet
    last_sent = [0.0]

    def state() -> Any:
        # Runs in the device thread at each timer tick: was the previous STATE answered before this one?
        st = state_fn()
        now = time.perf_counter()
        with lock:
            if mcu.enabled:
                acc["enabled_ticks"] += 1
                if now - last_sent[0] < 0.5 / (mcu.rate_hz or 1):
                    # The simulator itself woke late and sends two ticks back to back: no host could answer
                    # in between, so this is the simulator's miss, counted apart.
                    acc["burst_ticks"] += 1
                elif not fresh[0]:
                    acc["stale_ticks"] += 1
                waiting.append(now)
            fresh[0] = False
            last_sent[0] = now
        return st

    def handle(frame: Any) -> Any:
        if type(frame.message) is Setpoint:
            with lock:
                # How long the MCU waited for a fresh SETPOINT after each STATE (wire and host included).
                now = time.perf_counter()
                acc["rtt"].extend(now - t for t in waiting)
                waiting.clear()
                fresh[0] = True
                acc["setpoints"] += 1
        return handle_fn(frame)

    # A real MCU's timer is not preempted by other processes: where allowed, neither is the simulated one
    # (SCHED_FIFO above the daemon's core; the device thread inherits it).
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(20))
    except OSError as exc:
        print(f"simulator at normal priority: {exc}", file=sys.stderr)
    mcu.state = state  # type: ignore[method-assign]
    mcu.handle = handle  # type: ignore[method-assign]
    sim.start()
    print(sim.url, flush=True)
    try:
        for _line in sys.stdin:
            late = sim.stats().late_ticks  # not under `lock`: the device thread takes the sim's lock, then ours
            with lock:
                out = dict(acc, late_ticks=late)
                acc.update(enabled_ticks=0, stale_ticks=0, burst_ticks=0, setpoints=0, rtt=[])
            print(json.dumps(out), flush=True)
    finally:
        sim.stop()
    return 0


# ---------------------------------------------------------------------------------------------- child: host floor

def floor_child(rate: float, seconds: float) -> int:
    """Wake up every period and do nothing else, under SCHED_FIFO where allowed; prints one JSON line.

    The baseline for the missed ticks: how often this host delays a real-time process that has no work at all.
    A wake-up more than a period late is a period that process could not have answered in; the control loop
    needs two such processes (the simulator and the daemon's core) to wake on time every period.
    """
    fifo = True
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))  # the daemon's core's priority in the bench
    except OSError:
        fifo = False
    period = 1.0 / rate
    count = int(seconds * rate)
    late: list[float] = []
    lost = 0
    deadline = time.perf_counter()
    for _ in range(count):
        deadline += period
        wait = deadline - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        lateness = time.perf_counter() - deadline
        late.append(lateness)
        if lateness > period:
            lost += int(lateness / period)
            deadline = time.perf_counter()  # like a timer that skips what it missed, not a burst of catch-ups
    array = np.array(late)
    print(json.dumps({"fifo": fifo, "wakeups": count, "p99_us": float(np.percentile(array, 99)) * 1e6,
                      "max_us": float(array.max()) * 1e6, "over_half": int(np.sum(array > 0.5 * period)),
                      "lost": lost}))
    return 0


# ---------------------------------------------------------------------------------------------- child: HTTP load

def load_child(port: int, rate: float, seconds: float) -> int:
    """GET /v1/state at `rate` on a fixed schedule from a few keep-alive connections; prints one JSON line."""
    n_total = int(rate * seconds)
    start = time.perf_counter() + 0.05
    next_i = [0]
    lock = threading.Lock()
    latencies: list[float] = []
    lateness: list[float] = []
    errors = [0]

    def worker() -> None:
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
        while True:
            with lock:
                i = next_i[0]
                next_i[0] += 1
            if i >= n_total:
                break
            due = start + i / rate
            delay = due - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            t0 = time.perf_counter()
            try:
                conn.request("GET", "/v1/state")
                resp = conn.getresponse()
                resp.read()
                ok = resp.status == 200
            except (OSError, http.client.HTTPException):
                ok = False
                conn.close()
                conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
            t1 = time.perf_counter()
            with lock:
                if ok:
                    latencies.append(t1 - t0)
                    lateness.append(max(0.0, t0 - due))
                else:
                    errors[0] += 1
        conn.close()

    threads = [threading.Thread(target=worker, daemon=True) for _ in range(LOAD_THREADS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    elapsed = time.perf_counter() - start
    print(json.dumps({"requests": len(latencies), "errors": errors[0], "elapsed": elapsed,
                      "latency": latencies, "lateness": lateness}), flush=True)
    return 0


# ---------------------------------------------------------------------------------------------- parent

def pct(values: list[float], q: float) -> float:
    if not values:
        return math.nan
    return float(np.percentile(values, q))


class Http:
    def __init__(self, port: int) -> None:
        self.port = port
        self.conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)

    def call(self, method: str, path: str, body: dict[str, Any] | None = None) -> tuple[int, Any]:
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


class Run:
    """One simulator process and one daemon process at one loop rate and one control-core layout."""

    def __init__(self, rate: int, core: str) -> None:
        self.rate = rate
        self.core = core
        self.log_path = Path(f"/tmp/bench-loop-{os.getpid()}-{core.replace('@', '-').replace('+', '-')}-{rate}.log")

    def __enter__(self) -> Run:
        self.sim = subprocess.Popen([sys.executable, __file__, "--sim-child", "127.0.0.1:0"], stdin=subprocess.PIPE,
                                    stdout=subprocess.PIPE, text=True, cwd=ROOT)
        assert self.sim.stdout is not None
        url = self.sim.stdout.readline().strip()
        if not url.startswith("socket://"):
            raise RuntimeError(f"simulator did not start: {url!r}")
        self.port = free_port()
        script = Path(sys.executable).with_name("hexapod")
        # `hexapod serve`; the same entry point through -m when this interpreter has no console script beside it.
        hexapod = [str(script)] if script.exists() else [sys.executable, "-m", "service.cli"]
        spec, *flags = self.core.split("+")
        if unknown := set(flags) - {"fifo", "inline", "pin"}:
            raise ValueError(f"unknown layout flag(s) {sorted(unknown)} in {self.core!r}")
        layout, _, interval = spec.partition("@")
        env = dict(os.environ, HEXAPOD_CONTROL_CORE=layout, HEXAPOD_HTTP="inline" if "inline" in flags else "process")
        if interval:
            env["HEXAPOD_SWITCH_INTERVAL_MS"] = interval
        if "fifo" in flags:
            env["HEXAPOD_CORE_FIFO_PRIORITY"] = "10"
        if "pin" in flags:
            env["HEXAPOD_CORE_CPU"] = str(max(os.sched_getaffinity(0)))
        self.log = self.log_path.open("w")
        self.daemon = subprocess.Popen(
            [*hexapod, "serve", "--link", url, "--rate", str(self.rate), "--http", f"127.0.0.1:{self.port}",
             "--zenoh-listen", f"tcp/127.0.0.1:{free_port()}", "--log-level", "info"],
            stdout=self.log, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
        self.http = Http(self.port)
        deadline = time.monotonic() + 30
        while True:
            if self.daemon.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"daemon did not come up; see {self.log_path}")
            try:
                status, state = self.http.call("GET", "/v1/state")
                if status == 200 and state["mode"] == "disabled":
                    break
            except (OSError, http.client.HTTPException, ValueError):
                pass
            time.sleep(0.1)
        status, body = self.http.call("POST", "/v1/enable")
        if status >= 300:
            raise RuntimeError(f"enable failed: {status} {body}")
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        self.daemon.terminate()
        try:
            self.daemon.wait(10)
        except subprocess.TimeoutExpired:
            self.daemon.kill()
        assert self.sim.stdin is not None
        self.sim.stdin.close()
        self.sim.wait(10)
        self.log.close()
        if exc_type is None:  # the daemon's log is kept only when something went wrong
            self.log_path.unlink(missing_ok=True)

    def sim_stats(self) -> dict[str, Any]:
        assert self.sim.stdin is not None and self.sim.stdout is not None
        self.sim.stdin.write("stats\n")
        self.sim.stdin.flush()
        result: dict[str, Any] = json.loads(self.sim.stdout.readline())
        return result

    def loop_stats(self) -> dict[str, Any]:
        status, state = self.http.call("GET", "/v1/state")
        assert status == 200, state
        result: dict[str, Any] = state["loop"]
        return result

    def response_histogram(self) -> dict[float, float]:
        """The daemon's cumulative response-latency histogram from /metrics: upper bound (s) → count."""
        self.http.conn.request("GET", "/metrics")
        resp = self.http.conn.getresponse()
        return {float(sample.labels["le"]): sample.value  # float("+Inf") is inf
                for family in text_string_to_metric_families(resp.read().decode())
                for sample in family.samples if sample.name == "hexapod_response_latency_seconds_bucket"}

    def late_answers(self, before: dict[float, float], after: dict[float, float], limit: float) -> int:
        """Answers in the window later than `limit` s (the largest bucket bound not above it), from two scrapes."""
        bound = max(b for b in after if b <= limit)
        return round((after[math.inf] - before.get(math.inf, 0.0)) - (after[bound] - before.get(bound, 0.0)))

    def window(self, seconds: float, load: bool) -> dict[str, Any]:
        """Move back and forth for `seconds`, optionally under HTTP load; returns the window's figures."""
        loader = None
        if load:
            loader = subprocess.Popen([sys.executable, __file__, "--load-child", str(self.port), str(HTTP_LOAD_HZ),
                                       str(seconds)], stdout=subprocess.PIPE, text=True, cwd=ROOT)
            time.sleep(0.1)
        log_pos = self.log_path.stat().st_size
        self.sim_stats()  # zero the simulator's counters
        first = self.loop_stats()
        histogram = self.response_histogram()
        samples = [first]
        t_start = time.monotonic()
        # The daemon's statistics cover its last WINDOW_TICKS ticks: a poll before that many have passed would
        # count ticks from before this window (the previous window's, or the start-up's).
        next_poll = t_start + max(1.5, WINDOW_TICKS / self.rate)
        goal_rtt: list[float] = []
        refused = faults = 0
        i = 0
        while time.monotonic() - t_start < seconds:
            t0 = time.perf_counter()
            status, body = self.http.call("POST", "/v1/goal", {"pose": GOALS[i % 2]})
            goal_rtt.append(time.perf_counter() - t0)
            # From rest, then one that replaces it part of the way: a goal latency sample of each kind.
            replace = i % 2 == 0
            i += 1
            if status != 202:
                wait = 0.3
            else:
                duration = float(body["duration"])
                wait = duration * REPLACE_AT if replace else duration + 0.1
            if status != 202:
                refused += 1
                if status == 409:  # a fault (the loop fell behind): count it, clear it, carry on
                    faults += 1
                    self.http.call("POST", "/v1/reset")
                    self.http.call("POST", "/v1/enable")
            until = time.monotonic() + wait
            while (now := time.monotonic()) < until:
                if now >= next_poll:
                    samples.append(self.loop_stats())
                    next_poll += 1.5
                time.sleep(min(0.05, until - now))
        samples.append(self.loop_stats())
        histogram_after = self.response_histogram()
        elapsed = time.monotonic() - t_start
        sim = self.sim_stats()
        last = samples[-1]
        with self.log_path.open() as f:
            f.seek(log_pos)
            text = f.read()
            goals = [(float(a), float(b)) for a, b in GOAL_LINE.findall(text)]
            replaced = [float(a) for a in REPLACED_LINE.findall(text)]
        out: dict[str, Any] = {
            "rate_hz": statistics.median(s["rate_hz"] for s in samples[1:]),
            "ticks": last["ticks"] - first["ticks"],
            "elapsed": elapsed,
            "lat_p50": statistics.median(s["latency_p50_us"] for s in samples[1:]),
            "lat_p99": max(s["latency_p99_us"] for s in samples[1:]),
            "lat_max": max(s["latency_max_us"] for s in samples[1:]),
            "cmp_p50": statistics.median(s["compute_p50_us"] for s in samples[1:]),
            "cmp_p99": max(s["compute_p99_us"] for s in samples[1:]),
            "cmp_max": max(s["compute_max_us"] for s in samples[1:]),
            "missed": last["missed"] - first["missed"],
            "overruns": last["overruns"] - first["overruns"],
            "rtt_p50": pct(sim["rtt"], 50) * 1e6,
            "rtt_p99": pct(sim["rtt"], 99) * 1e6,
            "rtt_max": max(sim["rtt"], default=math.nan) * 1e6,
            "enabled_ticks": sim["enabled_ticks"],
            "stale_ticks": sim["stale_ticks"],
            "late_half": self.late_answers(histogram, histogram_after, 0.5 / self.rate),
            "late_full": self.late_answers(histogram, histogram_after, 1.0 / self.rate),
            "burst_ticks": sim["burst_ticks"],
            "sim_late": sim["late_ticks"],
            "goals": len(goal_rtt),
            "refused": refused,
            "faults": faults,
            "goal_rtt_p50": pct(goal_rtt, 50) * 1e3,
            "goal_p50": pct([g for g, _ in goals], 50),
            "goal_max": max((g for g, _ in goals), default=math.nan),
            "goal_noplan_p50": pct([g - p for g, p in goals], 50),
            "goal_noplan_max": max((g - p for g, p in goals), default=math.nan),
            "replaced_p50": pct(replaced, 50),
            "replaced_max": max(replaced, default=math.nan),
        }
        if loader is not None:
            stdout, _ = loader.communicate(timeout=seconds + 30)
            res = json.loads(stdout)
            out.update(http_rate=res["requests"] / res["elapsed"], http_errors=res["errors"],
                       http_p50=pct(res["latency"], 50) * 1e3, http_p99=pct(res["latency"], 99) * 1e3,
                       http_max=max(res["latency"], default=math.nan) * 1e3,
                       http_late_p99=pct(res["lateness"], 99) * 1e3)
        return out


ROWS = (
    ("loop rate (Hz)", "rate_hz", ".1f"),
    ("ticks in window", "ticks", "d"),
    ("response p50 (µs)", "lat_p50", ".0f"),
    ("response p99 (µs)", "lat_p99", ".0f"),
    ("response max (µs)", "lat_max", ".0f"),
    ("MCU wait STATE→SETPOINT p50 (µs)", "rtt_p50", ".0f"),
    ("MCU wait STATE→SETPOINT p99 (µs)", "rtt_p99", ".0f"),
    ("MCU wait STATE→SETPOINT max (µs)", "rtt_max", ".0f"),
    ("ticks without fresh SETPOINT", "stale_ticks", "d"),
    ("  daemon answers > ½ period late", "late_half", "d"),
    ("  daemon answers > 1 period late", "late_full", "d"),
    ("enabled MCU ticks", "enabled_ticks", "d"),
    ("  simulator's own late ticks", "burst_ticks", "d"),
    ("missed STATE (gaps)", "missed", "d"),
    ("compute overruns", "overruns", "d"),
    ("compute p50 (µs)", "cmp_p50", ".0f"),
    ("compute p99 (µs)", "cmp_p99", ".0f"),
    ("compute max (µs)", "cmp_max", ".0f"),
    ("goals (refused)", "goals", "d"),
    ("faults (reset, re-enabled)", "faults", "d"),
    ("goal→1st SETPOINT p50 (ms)", "goal_p50", ".2f"),
    ("goal→1st SETPOINT max (ms)", "goal_max", ".2f"),
    ("  without planning p50 (ms)", "goal_noplan_p50", ".2f"),
    ("  without planning max (ms)", "goal_noplan_max", ".2f"),
    ("  replacing a moving goal p50 (ms)", "replaced_p50", ".2f"),
    ("  replacing a moving goal max (ms)", "replaced_max", ".2f"),
    ("POST /v1/goal round trip p50 (ms)", "goal_rtt_p50", ".2f"),
)
RATIO_KEYS = {"lat_p50", "lat_p99", "lat_max", "rtt_p50", "rtt_p99", "rtt_max", "cmp_p50", "cmp_p99"}


def host_floor(rate: int, seconds: float) -> dict[str, Any]:
    """The host's own wake-up misses at `rate`, measured by `floor_child` alone, just before a run."""
    out = subprocess.run([sys.executable, __file__, "--floor-child", str(rate), str(seconds)], capture_output=True,
                         text=True, check=True, cwd=ROOT)
    floor: dict[str, Any] = json.loads(out.stdout)
    return floor


def report(rate: int, core: str, idle: dict[str, Any], loaded: dict[str, Any], floor: dict[str, Any]) -> None:
    print(f"\n-- {rate} Hz, control core: {core}")
    print(f"{'':36s}{'idle':>12s}{'200 req/s':>12s}{'ratio':>8s}")
    for label, key, fmt in ROWS:
        a, b = idle[key], loaded[key]
        ratio = f"{b / a:8.2f}" if key in RATIO_KEYS and a else ""
        if key == "goals":
            ga, gb = f"{a} ({idle['refused']})", f"{b} ({loaded['refused']})"
            print(f"{label:36s}{ga:>12s}{gb:>12s}")
            continue
        print(f"{label:36s}{a:>12{fmt}}{b:>12{fmt}}{ratio}")
    print(f"{'HTTP load: achieved (req/s)':36s}{'':12s}{loaded['http_rate']:>12.1f}"
          f"   errors {loaded['http_errors']}")
    print(f"{'HTTP GET /v1/state p50/p99/max (ms)':36s}{'':12s}"
          f"{loaded['http_p50']:.2f}/{loaded['http_p99']:.2f}/{loaded['http_max']:.2f}"
          f"   schedule lateness p99 {loaded['http_late_p99']:.2f} ms")
    policy = "SCHED_FIFO" if floor["fifo"] else "normal priority"
    print(f"{'host floor: probe that only wakes up':36s}{floor['wakeups']:>12d} wake-ups ({policy}), "
          f"p99 {floor['p99_us']:.0f} µs late, max {floor['max_us']:.0f} µs")
    print(f"{'  wake-ups > ½ period late':36s}{floor['over_half']:>12d}")
    print(f"{'  periods lost (> 1 period late)':36s}{floor['lost']:>12d}")
    period_us = 1e6 / rate
    goal_target = period_us / 1e3 + 1
    verdict = {
        "rate within 1 %": abs(loaded["rate_hz"] - rate) <= 0.01 * rate,
        "response p99 <= 300 µs under load": loaded["lat_p99"] <= 300,
        "no tick without a fresh SETPOINT": loaded["stale_ticks"] == 0 and idle["stale_ticks"] == 0,
        f"goal latency <= 1 tick + 1 ms ({goal_target:.1f} ms), p50 under load": loaded["goal_p50"] <= goal_target,
        "  the same without planning": loaded["goal_noplan_p50"] <= goal_target,
    }
    for what, ok in verdict.items():
        print(f"  target {what}: {'met' if ok else 'NOT met'}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sim-child", metavar="HOST:PORT", help=argparse.SUPPRESS)
    parser.add_argument("--load-child", nargs=3, metavar=("PORT", "RATE", "SECONDS"), help=argparse.SUPPRESS)
    parser.add_argument("--floor-child", nargs=2, metavar=("RATE", "SECONDS"), help=argparse.SUPPRESS)
    parser.add_argument("--seconds", type=float, default=10.0, help="length of each window (default 10)")
    parser.add_argument("--quick", action="store_true", help="3 s windows")
    parser.add_argument("--rates", default="500,1000", help="loop rates, comma-separated (default 500,1000)")
    parser.add_argument("--cores", default=DEFAULT_LAYOUTS,
                        help="layouts to compare, comma-separated: thread (the core on its own thread and event "
                             "loop), loop (the core on the daemon's main event loop); thread@MS also sets the GIL "
                             "switch interval in ms; +fifo puts the core's thread under SCHED_FIFO; +inline "
                             f"serves HTTP on the daemon's main event loop, not in its own process "
                             f"(default {DEFAULT_LAYOUTS})")
    args = parser.parse_args()
    if args.sim_child:
        return sim_child(args.sim_child)
    if args.load_child:
        port, rate, seconds = args.load_child
        return load_child(int(port), float(rate), float(seconds))
    if args.floor_child:
        rate_text, seconds_text = args.floor_child
        return floor_child(float(rate_text), float(seconds_text))
    seconds = 3.0 if args.quick else args.seconds
    print(f"control loop: {seconds:g} s windows, HTTP load {HTTP_LOAD_HZ:g} req/s of GET /v1/state, "
          f"{os.cpu_count()} CPUs")
    for core in args.cores.split(","):
        for rate in (int(r) for r in args.rates.split(",")):
            floor = host_floor(rate, seconds)
            with Run(rate, core) as run:
                idle = run.window(seconds, load=False)
                loaded = run.window(seconds, load=True)
            report(rate, core, idle, loaded, floor)
    return 0


if __name__ == "__main__":
    sys.exit(main())
