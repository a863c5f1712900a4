"""The layout comparison: response and goal latency per control-core layout, idle and under HTTP load.

For each loop rate and layout one daemon runs an idle window, then a window under 200 req/s of GET /v1/state
(bench/lib/children.py's `load_child`); the loaded figures are also given as ratios to the idle ones, the
baseline measured in the same run. The robot moves in both: a goal from rest, a second goal that replaces it
40 % of the way, wait for arrival, again.
"""

from __future__ import annotations

import json
import math
import os
import re
import statistics
import subprocess
import time
from typing import Any

from prometheus_client.parser import text_string_to_metric_families

from bench.lib.daemon import GOALS, ROOT, Run, child_command, pct
from service.loopstats import WINDOW_TICKS

HTTP_LOAD_HZ = 200.0
DEFAULT_LAYOUTS = "thread+fifo+pin,thread+fifo,thread+fifo+inline,thread,loop+inline"
GOAL_LINE = re.compile(r"first SETPOINT ([0-9.]+) ms after the request \(planning ([0-9.]+) ms\)")
REPLACED_LINE = re.compile(r"first SETPOINT ([0-9.]+) ms after the request \(planning [0-9.]+ ms, replacing a moving")
# Every other goal is sent this far into the one before (a fraction of its duration), replacing it while it moves.
REPLACE_AT = 0.4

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


def layout_env(core: str) -> dict[str, str]:
    """The daemon's environment for a layout name such as ``thread+fifo+pin`` or ``thread@0.1``.

    Raises:
        ValueError: an unknown ``+flag``.
    """
    spec, *flags = core.split("+")
    if unknown := set(flags) - {"fifo", "inline", "pin"}:
        raise ValueError(f"unknown layout flag(s) {sorted(unknown)} in {core!r}")
    layout, _, interval = spec.partition("@")
    env = {"HEXAPOD_CONTROL_CORE": layout, "HEXAPOD_HTTP": "inline" if "inline" in flags else "process"}
    if interval:
        env["HEXAPOD_SWITCH_INTERVAL_MS"] = interval
    if "fifo" in flags:
        env["HEXAPOD_CORE_FIFO_PRIORITY"] = "10"
    if "pin" in flags:
        env["HEXAPOD_CORE_CPU"] = str(max(os.sched_getaffinity(0)))
    return env


def response_histogram(run: Run) -> dict[float, float]:
    """The daemon's cumulative response-latency histogram from /metrics: upper bound (s) → count."""
    run.http.conn.request("GET", "/metrics")
    resp = run.http.conn.getresponse()
    return {float(sample.labels["le"]): sample.value  # float("+Inf") is inf
            for family in text_string_to_metric_families(resp.read().decode())
            for sample in family.samples if sample.name == "hexapod_response_latency_seconds_bucket"}


def late_answers(before: dict[float, float], after: dict[float, float], limit: float) -> int:
    """Answers in the window later than `limit` s (the largest bucket bound not above it), from two scrapes."""
    bound = max(b for b in after if b <= limit)
    return round((after[math.inf] - before.get(math.inf, 0.0)) - (after[bound] - before.get(bound, 0.0)))


def window(run: Run, seconds: float, load: bool) -> dict[str, Any]:
    """Move back and forth for `seconds`, optionally under HTTP load.

    Args:
        run: the running daemon.
        seconds: the window's length.
        load: whether a load generator sends GET /v1/state meanwhile.

    Returns:
        The window's figures, keyed as in ROWS (and ``http_*`` under load).
    """
    loader = None
    if load:
        loader = subprocess.Popen(child_command("--load-child", str(run.port), str(HTTP_LOAD_HZ), str(seconds)),
                                  stdout=subprocess.PIPE, text=True, cwd=ROOT)
        time.sleep(0.1)
    log_pos = run.log_path.stat().st_size
    run.sim_stats()  # zero the simulator's counters
    first = run.loop_stats()
    histogram = response_histogram(run)
    samples = [first]
    t_start = time.monotonic()
    # The daemon's statistics cover its last WINDOW_TICKS ticks: a poll before that many have passed would
    # count ticks from before this window (the previous window's, or the start-up's).
    next_poll = t_start + max(1.5, WINDOW_TICKS / run.rate)
    goal_rtt: list[float] = []
    refused = faults = 0
    i = 0
    while time.monotonic() - t_start < seconds:
        t0 = time.perf_counter()
        status, body = run.http.call("POST", "/v1/goal", {"pose": GOALS[i % 2]})
        goal_rtt.append(time.perf_counter() - t0)
        # From rest, then one that replaces it part of the way: a goal latency sample of each kind.
        replace = i % 2 == 0
        i += 1
        if status != 202:
            wait = 0.3
            refused += 1
            if status == 409:  # a fault (the loop fell behind): count it, clear it, carry on
                faults += 1
                run.recover()
        else:
            duration = float(body["duration"])
            wait = duration * REPLACE_AT if replace else duration + 0.1
        until = time.monotonic() + wait
        while (now := time.monotonic()) < until:
            if now >= next_poll:
                samples.append(run.loop_stats())
                next_poll += 1.5
            time.sleep(min(0.05, until - now))
    samples.append(run.loop_stats())
    histogram_after = response_histogram(run)
    elapsed = time.monotonic() - t_start
    sim = run.sim_stats()
    last = samples[-1]
    text = run.log_since(log_pos)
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
        "late_half": late_answers(histogram, histogram_after, 0.5 / run.rate),
        "late_full": late_answers(histogram, histogram_after, 1.0 / run.rate),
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


def host_floor(rate: int, seconds: float) -> dict[str, Any]:
    """The host's own wake-up misses at `rate`, measured by `floor_child` alone, just before a run."""
    out = subprocess.run(child_command("--floor-child", str(rate), str(seconds)), capture_output=True,
                         text=True, check=True, cwd=ROOT)
    floor: dict[str, Any] = json.loads(out.stdout)
    return floor


def report(rate: int, core: str, idle: dict[str, Any], loaded: dict[str, Any], floor: dict[str, Any]) -> None:
    """Print one layout's table: idle, loaded, their ratio; the host's floor; the targets met or not."""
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


def compare(cores: str, rates: str, seconds: float) -> None:
    """Run every layout at every rate, each with its host floor just before; print each one's report.

    Raises:
        RuntimeError: a daemon or the simulator did not start.
        ValueError: an unknown layout flag.
    """
    print(f"control loop: {seconds:g} s windows, HTTP load {HTTP_LOAD_HZ:g} req/s of GET /v1/state, "
          f"{os.cpu_count()} CPUs")
    for core in cores.split(","):
        env = layout_env(core)
        for rate in (int(r) for r in rates.split(",")):
            floor = host_floor(rate, seconds)
            with Run(rate, core, env) as run:
                idle = window(run, seconds, load=False)
                loaded = window(run, seconds, load=True)
            report(rate, core, idle, loaded, floor)
