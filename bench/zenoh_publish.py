"""Cost of StateBus.publish_state per call, against json.dumps of the same sample measured in the same run.

publish_state runs on every control tick (up to 1 kHz), so its cost is budget taken from the loop. Absolute
times depend on the machine; the ratios to the json.dumps baseline are what to compare between runs.
Loopback only: one publishing session, optionally one subscriber session connected to it.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

# The checkout first on sys.path, for tests.net (shared with the test suite); bench/ off it, where
# `python bench/zenoh_publish.py` puts it and bench/kinematics.py would shadow the package (`make bench` runs
# with -P).
if sys.path and Path(sys.path[0]).resolve() == Path(__file__).resolve().parent:
    sys.path.pop(0)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from kinematics import Pose
from service.bus import StateBus, open_session, zenoh_config
from service.model import LinkStats, LoopStats, Mode, PoseReading, StateSnapshot
from service.views import state_dict
from tests.net import free_port

CALLS = 20_000
REPEATS = 5
WAIT_S = 20.0
# Counts samples on argv[2] from the endpoint argv[1] until its stdin closes, then prints the count.
SUBSCRIBER = """
import sys, threading
from service.bus import open_session, zenoh_config
n = 0
lock = threading.Lock()
def count(_):
    global n
    with lock:
        n += 1
s = open_session(zenoh_config(listen=(), connect=(sys.argv[1],)))
s.declare_subscriber(sys.argv[2], count)
sys.stdin.read()
s.close()
print(n)
"""


def make_snapshot(seq: int) -> StateSnapshot:
    drives = tuple(math.radians(a) for a in (10.0, -20.0, 30.0, -40.0, 50.0, -60.0))
    return StateSnapshot(
        robot="bench", stamp=time.time(), sequence=seq, mode=Mode.MOVING,
        link=LinkStats(connected=True), loop=LoopStats(target_rate=1000.0),
        measured=PoseReading(Pose.from_xyzrpy(0.012, -0.034, 0.151, 0.04, -0.02, 0.5), drives),
        commanded=PoseReading(Pose.from_xyzrpy(0.010, -0.030, 0.150, 0.03, -0.01, 0.5), drives),
        tracking_error=0.013,
    )


def per_call(fn: Callable[[], object]) -> float:
    """Best-of-REPEATS mean seconds per call (best: the least disturbed by the rest of the machine)."""
    best = math.inf
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for _ in range(CALLS):
            fn()
        best = min(best, (time.perf_counter() - t0) / CALLS)
    return best


def main() -> int:
    snap = make_snapshot(1)
    compact = state_dict(snap, full=False)
    results: dict[str, float] = {}
    results["json.dumps(compact dict)  [baseline]"] = per_call(lambda: json.dumps(compact))
    results["state_dict + json.dumps"] = per_call(lambda: json.dumps(state_dict(snap, full=False)))

    ep = f"tcp/127.0.0.1:{free_port()}"
    pub_session = open_session(zenoh_config(listen=(ep,)))
    subscriber: subprocess.Popen[str] | None = None
    try:
        with StateBus(pub_session, "bench") as bus:
            results["publish_state, no subscriber"] = per_call(lambda: bus.publish_state(snap))
            # The subscriber lives in its own process, as a real watcher would: in this one its callbacks
            # would compete for the GIL and inflate the publisher's numbers.
            subscriber = subprocess.Popen(
                [sys.executable, "-c", SUBSCRIBER, ep, bus.state_key],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
            )
            deadline = time.monotonic() + WAIT_S
            while not bus.has_subscribers and time.monotonic() < deadline:
                time.sleep(0.01)
            if not bus.has_subscribers:
                print("subscriber never matched", file=sys.stderr)
                return 1
            results["publish_state, 1 subscriber"] = per_call(lambda: bus.publish_state(snap))
        with StateBus(pub_session, "bench", decimation=10) as bus10:
            results["publish_state, decimation=10, 1 sub"] = per_call(lambda: bus10.publish_state(snap))
        published = bus.stats.states_published + bus10.stats.states_published
        errors = bus.stats.publish_errors + bus10.stats.publish_errors
        time.sleep(1.0)  # let the last samples land before asking for the count
        out, _ = subscriber.communicate("", timeout=WAIT_S)
        received = int(out.split()[-1])
    finally:
        if subscriber is not None and subscriber.poll() is None:
            subscriber.kill()
            subscriber.communicate()
        pub_session.close()

    base = results["json.dumps(compact dict)  [baseline]"]
    print(f"{CALLS} calls x best of {REPEATS}; payload {len(json.dumps(compact))} bytes")
    for name, t in results.items():
        print(f"  {name:<40} {t * 1e6:8.2f} us/call  {t / base:6.2f} x baseline")
    print(f"  published {published}, subscriber received {received}, publish errors {errors}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
