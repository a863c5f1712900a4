"""What the console's state stream costs the daemon: its CPU with 0, 1 and 3 streams open (docs/console.md).

Run by hand, not by pytest (a measurement, not a test): ``.venv/bin/python -m tests.console.measure_cpu``.
It starts ``hexapod serve`` as shipped (sim://, 500 Hz) on free loopback ports, and per window reads the
daemon's and its HTTP process's utime + stime from /proc (bench/lib/procfs.py, as `make bench` does) while
that many clients read GET /v1/stream: plain readers (every event read and parsed), or with ``--browsers``
console pages in Debian's headless chromium, the 3D view and plots drawn (the browser's own CPU is not
counted: it is the viewing machine's). Windows
alternate so that a neighbour's load on a shared machine shows up as a spread, not as a trend.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import httpx

from bench.lib.procfs import children, cpu_seconds
from tests.net import endpoint, free_port


def _reader(url: str, stop: threading.Event, counts: list[int], slot: int) -> None:
    with httpx.Client(timeout=30.0) as client, client.stream("GET", url + "/v1/stream") as response:
        for line in response.iter_lines():
            if line.startswith("data: "):
                json.loads(line[6:])
                counts[slot] += 1
            if stop.is_set():
                return


def _browsers(url: str, stop: threading.Event, counts: list[int], started: threading.Event) -> None:
    """``len(counts)`` console pages in Debian's headless chromium (as tests/console opens them) until ``stop``."""
    from playwright.sync_api import sync_playwright

    from tests.console.conftest import CHROMIUM, CHROMIUM_FLAGS

    with sync_playwright() as driver, tempfile.TemporaryDirectory(prefix="console-cpu-profile-") as profile:
        context = driver.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, args=CHROMIUM_FLAGS,
                                                            headless=True, viewport={"width": 1280, "height": 900})
        pages = []
        for _ in counts:
            page = context.new_page()
            page.goto(url + "/")
            page.wait_for_selector('#scene[data-drawn="true"]')
            pages.append(page)
        started.set()
        stop.wait()
        context.close()


def _window(url: str, pids: dict[str, int], clients: int, seconds: float, browsers: bool) -> dict[str, float]:
    stop = threading.Event()
    counts = [0] * clients
    started = threading.Event()
    if browsers and clients:
        threads = [threading.Thread(target=_browsers, args=(url, stop, counts, started), daemon=True)]
    else:
        started.set()
        threads = [threading.Thread(target=_reader, args=(url, stop, counts, i), daemon=True) for i in range(clients)]
    for t in threads:
        t.start()
    started.wait(60)
    time.sleep(1.0)  # the streams open and settle before the window starts
    before = {name: cpu_seconds(pid) for name, pid in pids.items()}
    counts_before = sum(counts)
    t0 = time.monotonic()
    time.sleep(seconds)
    elapsed = time.monotonic() - t0
    used = {name: (cpu_seconds(pid) - before[name]) / elapsed * 100 for name, pid in pids.items()}
    rate = (sum(counts) - counts_before) / elapsed / max(clients, 1)
    stop.set()
    for t in threads:
        t.join(timeout=30)
    return {**used, "events_per_s_per_client": float("nan") if browsers else rate}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0, help="length of each window")
    parser.add_argument("--rounds", type=int, default=2, help="rounds of the 0, 1, 3 clients windows")
    parser.add_argument("--browsers", action="store_true",
                        help="the clients are console pages in headless chromium, not plain stream readers")
    args = parser.parse_args()
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory(prefix="console-cpu-") as folder:
        log = Path(folder) / "serve.log"
        with log.open("wb") as out:
            proc = subprocess.Popen([sys.executable, "-m", "service.cli", "serve", "--http", f"127.0.0.1:{port}",
                                     "--zenoh-listen", endpoint(free_port())], stdout=out, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 60
            while True:
                try:
                    with urllib.request.urlopen(url + "/v1/state", timeout=5) as r:
                        if json.loads(r.read())["measured"] is not None:
                            break
                except OSError:
                    pass
                if time.monotonic() > deadline or proc.poll() is not None:
                    print(log.read_text(), file=sys.stderr)
                    return 1
                time.sleep(0.2)
            time.sleep(3.0)  # start-up work (the warm-up plan, the first JIT calls) out of the way
            http = children(proc.pid)
            pids = {"daemon": proc.pid, **({"http": http[0]} if http else {})}
            results: dict[int, list[dict[str, float]]] = {0: [], 1: [], 3: []}
            for _ in range(args.rounds):
                for clients in (0, 1, 3):
                    results[clients].append(_window(url, pids, clients, args.seconds, args.browsers))
            what = "console pages in chromium" if args.browsers else "stream readers"
            print(f"hexapod serve (sim://, 500 Hz), {what}, {args.rounds} x {args.seconds:g} s per case; "
                  "CPU % of one core")
            for clients, runs in results.items():
                daemon = " ".join(f"{r['daemon']:5.2f}" for r in runs)
                worker = " ".join(f"{r.get('http', float('nan')):5.2f}" for r in runs)
                rate = " ".join(f"{r['events_per_s_per_client']:5.1f}" for r in runs)
                print(f"{clients} client(s): daemon {daemon} | HTTP process {worker} | states/s per client {rate}")
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    return 0


if __name__ == "__main__":
    sys.exit(main())
