"""`hexapod watch`: follow one robot's Zenoh state stream and events in a terminal, one line each."""

from __future__ import annotations

import argparse
import contextlib
import json
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any, TextIO

import zenoh

from service.bus._config import DEFAULT_ENDPOINT, events_key, open_session, state_key, zenoh_config
from service.bus._errors import BusError

__all__ = ["RateLimiter", "add_parser", "format_event", "format_sample", "run"]

# How long the main loop blocks at a time: short enough that Ctrl-C is seen promptly.
_POLL_S = 0.2
# A terminal that cannot keep up drops the oldest-first overflow instead of growing memory without bound.
_QUEUE_MAX = 1000


class RateLimiter:
    """Lets a line through at most `max_rate` times a second (0: always); `clock` is injectable for tests."""

    def __init__(self, max_rate: float, clock: Callable[[], float] = time.monotonic) -> None:
        if max_rate < 0:
            raise ValueError(f"max_rate must be >= 0 Hz, got {max_rate}")
        self._period = 0.0 if max_rate == 0 else 1.0 / max_rate
        self._clock = clock
        self._next = float("-inf")
        self._lock = threading.Lock()

    def allow(self) -> bool:
        with self._lock:
            now = self._clock()
            if now < self._next:
                return False
            # From now, not from the last slot: after a quiet spell we do not owe the terminal a burst.
            self._next = now + self._period
            return True


def _clock_text(stamp: Any) -> str:
    if not isinstance(stamp, int | float):
        return "--:--:--.---"
    t = time.localtime(stamp)
    return f"{time.strftime('%H:%M:%S', t)}.{int((stamp % 1) * 1000):03d}"


def _num(value: Any, width: int = 8) -> str:
    return f"{value:{width}.2f}" if isinstance(value, int | float) else f"{'-':>{width}}"


def format_sample(d: Mapping[str, Any]) -> str:
    """One terminal line for a state sample (JSON of `views.state_dict`): mode, pose, tracking error.

    The measured pose is shown when there is one (the commanded pose otherwise, marked ``cmd``).
    """
    reading = d.get("measured") or d.get("commanded")
    which = "meas" if d.get("measured") else ("cmd " if reading else "    ")
    pose: Mapping[str, Any] = (reading or {}).get("pose") or {}
    xyz = " ".join(f"{k}={_num(pose.get(k))}" for k in ("x", "y", "z"))
    rpy = " ".join(f"{k}={_num(pose.get(k), 7)}" for k in ("roll", "pitch", "yaw"))
    return (
        f"{_clock_text(d.get('stamp'))} {d.get('robot', '?')} #{d.get('sequence', '?')} "
        f"{d.get('mode', '?'):<12} "
        f"{which} {xyz} mm  {rpy} deg  err={_num(d.get('tracking_error'), 5)} deg"
    )


def format_event(d: Mapping[str, Any]) -> str:
    """One terminal line for an event (the JSON of `views.event_dict`): kind, then its other fields."""
    rest = " ".join(
        f"{k}={json.dumps(v, separators=(',', ':')) if not isinstance(v, str) else v}"
        for k, v in d.items()
        if k not in ("robot", "kind", "stamp")
    )
    return f"{_clock_text(d.get('stamp'))} {d.get('robot', '?')} EVENT {d.get('kind', '?')} {rest}".rstrip()


def add_parser(subparsers: Any) -> None:
    """Register ``hexapod watch`` on an argparse subparsers object; `run` is set as its ``func`` default."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "watch",
        help="follow a robot's Zenoh state stream and events",
        description="Print one line per state sample (at most --max-rate a second) and every event.",
    )
    p.add_argument("--robot", default="default", help="robot name (default: %(default)s)")
    p.add_argument("--connect", default=DEFAULT_ENDPOINT, metavar="ENDPOINT",
                   help="Zenoh endpoint of the daemon (default: %(default)s)")
    p.add_argument("--max-rate", type=float, default=10.0, metavar="HZ",
                   help="most state lines a second; 0: every sample (default: %(default)s)")
    p.add_argument("--count", type=int, default=None, metavar="N", help="stop after N lines")
    p.add_argument("--json", action="store_true", help="print the raw JSON payloads instead")
    p.set_defaults(func=run)


def run(args: argparse.Namespace, *, out: TextIO | None = None) -> int:
    """Run ``hexapod watch`` until Ctrl-C or `--count` lines. Returns the exit status (0 ok, 2 bad usage)."""
    out = out if out is not None else sys.stdout
    if args.count is not None and args.count < 1:
        print("hexapod watch: --count must be >= 1", file=sys.stderr)
        return 2
    try:
        limiter = RateLimiter(args.max_rate)
        keys = (state_key(args.robot), events_key(args.robot))
        # Listen nowhere: a watcher must not take the daemon's port, it only connects to it.
        session = open_session(zenoh_config(listen=(), connect=(args.connect,)))
    except (BusError, ValueError) as exc:
        print(f"hexapod watch: {exc}", file=sys.stderr)
        return 2

    lines: queue.Queue[tuple[str, bytes]] = queue.Queue(maxsize=_QUEUE_MAX)

    def enqueue(kind: str, sample: zenoh.Sample) -> None:
        # Rate-limit here, on Zenoh's thread, so samples the terminal will not show are never parsed.
        if kind == "state" and not limiter.allow():
            return
        with contextlib.suppress(queue.Full):
            lines.put_nowait((kind, sample.payload.to_bytes()))

    printed = 0
    # Ctrl-C sets a flag instead of raising KeyboardInterrupt wherever the main thread happens to be: raised
    # inside the queue's lock handling it could leave that lock held, and Zenoh's callback thread, blocked on it,
    # would then keep session.close() waiting for ever.
    interrupted = threading.Event()
    previous = _on_sigint(interrupted)
    subscribers: list[Any] = []
    try:
        subscribers.append(session.declare_subscriber(keys[0], lambda s: enqueue("state", s)))
        subscribers.append(session.declare_subscriber(keys[1], lambda s: enqueue("event", s)))
        while (args.count is None or printed < args.count) and not interrupted.is_set():
            try:
                kind, payload = lines.get(timeout=_POLL_S)
            except queue.Empty:
                continue
            if args.json:
                text = payload.decode("utf-8", "replace")
            else:
                try:
                    d = json.loads(payload)
                except ValueError:
                    print(f"hexapod watch: bad {kind} payload ({len(payload)} bytes)", file=sys.stderr)
                    continue
                text = format_sample(d) if kind == "state" else format_event(d)
            print(text, file=out, flush=True)
            printed += 1
    except KeyboardInterrupt:  # Ctrl-C before the handler was in place, or where signals cannot be handled
        pass
    finally:
        _restore_sigint(previous)
        with contextlib.suppress(zenoh.ZError):
            for subscriber in subscribers:
                subscriber.undeclare()  # type: ignore[no-untyped-call, unused-ignore]
        session.close()  # type: ignore[no-untyped-call]
    return 0


def _on_sigint(flag: threading.Event) -> Any:
    if threading.current_thread() is not threading.main_thread():
        return None  # only the main thread may install handlers (e.g. `run` called from a test's thread)
    return signal.signal(signal.SIGINT, lambda _sig, _frame: flag.set())


def _restore_sigint(previous: Any) -> None:
    if previous is not None:
        signal.signal(signal.SIGINT, previous)
