"""The bench's child processes, each started as ``python bench/loop.py --<name>-child ...`` (bench/loop.py's main).

Each runs in a process of its own so that no GIL is shared with the daemon or with the bench's own measuring.
"""

from __future__ import annotations

import http.client
import json
import os
import sys
import threading
import time
from typing import Any

import numpy as np

LOAD_THREADS = 4


# ---------------------------------------------------------------------------------------------- child: simulator

def sim_child(listen: str) -> int:
    """The simulated MCU on TCP; answers each 'stats' line on stdin with one JSON line of counters since the last.

    Args:
        listen: ``HOST:PORT`` to listen on (port 0: any); the URL to connect to is the first line printed.

    Returns:
        0, once stdin closes.
    """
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

    Args:
        rate: wake-ups per second.
        seconds: how long to probe.

    Returns:
        0.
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


# ---------------------------------------------------------------------------------------------- child: answer floor

def answer_child(url: str, seconds: float, mode: str) -> int:
    """Answer every STATE of the simulator at `url` with one SETPOINT and do nothing else; prints one JSON line.

    What a control loop cannot cost less than on this host and link, whatever it computes: the daemon's link
    (uvloop's TCP transport) and, with mode ``session``, `protocol.HostSession` decoding each STATE and encoding
    each SETPOINT, as the daemon's core does. Mode ``raw`` writes the same SETPOINT's bytes again without decoding
    anything (the wire and the event loop alone). The drives are enabled and hold where they are, as in the load
    mode's hold phases.

    Args:
        url: ``socket://HOST:PORT`` of a simulator that nothing else is connected to.
        seconds: how long to measure, after a second of warming up.
        mode: ``session`` or ``raw``.

    Returns:
        0.
    """
    import asyncio
    import resource

    import uvloop

    from protocol import Disable, Enable, HostSession, Setpoint, StateReceived, Synced
    from service.calibration import Calibration

    host, _, port = url.removeprefix("socket://").rpartition(":")
    session = HostSession("binary", channels=6)
    answered = [0]
    raw: list[bytes] = []

    async def run() -> dict[str, float]:
        loop = asyncio.get_running_loop()
        synced: asyncio.Future[Synced] = loop.create_future()
        first: asyncio.Future[StateReceived] = loop.create_future()
        setpoint: list[Setpoint] = []

        class Answer(asyncio.Protocol):
            transport: asyncio.Transport

            def connection_made(self, transport: asyncio.BaseTransport) -> None:
                self.transport = transport  # type: ignore[assignment]

            def data_received(self, data: bytes) -> None:
                if raw:
                    answered[0] += 1
                    self.transport.write(raw[0])
                    return
                for event in session.receive(data):
                    if type(event) is StateReceived:
                        if not first.done():
                            first.set_result(event)
                        if setpoint:
                            answered[0] += 1
                            self.transport.write(session.send(setpoint[0]))
                    elif isinstance(event, Synced) and not synced.done():
                        synced.set_result(event)

        transport, _ = await loop.create_connection(Answer, host, int(port))
        transport.write(session.hello())
        await asyncio.wait_for(synced, 5.0)
        transport.write(session.configure(500, 100))
        transport.write(session.send(Disable()))
        state = (await asyncio.wait_for(first, 5.0)).state
        angles = tuple(float(a) for a in Calibration.default().angles_from_reading(state.adc))
        setpoint.append(Setpoint(angles))
        transport.write(session.send(Enable()))
        transport.write(session.send(setpoint[0]))
        if mode == "raw":
            raw.append(session.send(setpoint[0]))
        await asyncio.sleep(1.0)
        n0, r0 = answered[0], resource.getrusage(resource.RUSAGE_SELF)
        await asyncio.sleep(seconds)
        n1, r1 = answered[0], resource.getrusage(resource.RUSAGE_SELF)
        transport.close()
        ticks = max(1, n1 - n0)
        user, system = r1.ru_utime - r0.ru_utime, r1.ru_stime - r0.ru_stime
        return {"ticks": n1 - n0, "cpu_tick_us": (user + system) / ticks * 1e6, "user_tick_us": user / ticks * 1e6,
                "sys_tick_us": system / ticks * 1e6}

    print(json.dumps({"mode": mode, **uvloop.run(run())}))
    return 0


# ---------------------------------------------------------------------------------------------- child: HTTP load

def load_child(port: int, rate: float, seconds: float) -> int:
    """GET /v1/state at `rate` on a fixed schedule from a few keep-alive connections; prints one JSON line.

    Args:
        port: the daemon's REST port on 127.0.0.1.
        rate: requests per second, all connections together.
        seconds: how long to send them.

    Returns:
        0.
    """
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


# ---------------------------------------------------------------------------------------------- child: CPU burner

def burn_child(seconds: float) -> int:
    """Spin on the CPU at normal priority for `seconds`, then exit: the load mode's stand-in for other work.

    The deadline is its own, so a burner outlives a bench that died by at most that long.

    Args:
        seconds: how long to spin.

    Returns:
        0.
    """
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        pass
    return 0
