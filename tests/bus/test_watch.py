"""`hexapod watch`: line formatting, the terminal rate limit, and the command run in-process on real Zenoh."""

from __future__ import annotations

import argparse
import io
import itertools
import json
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator

import pytest
import zenoh

from service.bus import StateBus, add_parser, format_event, format_sample, run
from service.bus._watch import RateLimiter
from service.model import EventKind, Mode
from tests.bus.conftest import event, snapshot
from tests.net import endpoint, free_port


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="hexapod")
    add_parser(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(argv)


def test_parser_defaults_follow_the_daemon_defaults() -> None:
    args = parse(["watch"])
    assert (args.robot, args.connect, args.max_rate, args.count, args.json) == (
        "default", "tcp/127.0.0.1:7447", 10.0, None, False)
    assert args.func is run


def test_sample_line_shows_mode_pose_in_mm_and_degrees_and_tracking_error() -> None:
    d = {"robot": "alpha", "stamp": 0.0, "sequence": 7, "mode": "moving", "tracking_error": 0.75,
         "measured": {"pose": {"x": 12.0, "y": -34.0, "z": 151.0, "roll": 2.5, "pitch": -1.25, "yaw": 30.0},
                      "drive_angles": [0.0] * 6},
         "commanded": None}
    line = format_sample(d)
    for part in ("alpha", "#7", "moving", "x=   12.00", "y=  -34.00", "z=  151.00", "mm",
                 "roll=   2.50", "pitch=  -1.25", "yaw=  30.00", "deg", "err= 0.75"):
        assert part in line, (part, line)
    assert "\n" not in line


def test_sample_line_without_readings_still_prints() -> None:
    line = format_sample({"robot": "a", "stamp": 1.0, "sequence": 0, "mode": "disconnected",
                          "measured": None, "commanded": None, "tracking_error": None})
    assert "disconnected" in line and "x=       -" in line and "err=    -" in line


def test_event_line_names_the_kind_and_fields() -> None:
    line = format_event({"robot": "a", "kind": "mode", "stamp": 1.0, "from": "disabled", "to": "enabled",
                         "pose": {"x": 1.0}})
    for part in ("EVENT mode", "from=disabled", "to=enabled", 'pose={"x":1.0}'):
        assert part in line, (part, line)


def test_rate_limiter_lets_through_at_most_max_rate_per_second() -> None:
    now = [0.0]
    limit = RateLimiter(10.0, clock=lambda: now[0])
    passed = 0
    for _ in range(1000):  # one simulated second at 1 kHz
        passed += limit.allow()
        now[0] += 0.001
    assert 9 <= passed <= 11


def test_rate_limiter_zero_means_every_sample() -> None:
    limit = RateLimiter(0.0, clock=lambda: 0.0)
    assert all(limit.allow() for _ in range(100))
    with pytest.raises(ValueError, match="max_rate"):
        RateLimiter(-1.0)


def publish_until(stop: threading.Event, session: zenoh.Session, robots: tuple[str, ...]) -> threading.Thread:
    """A fake daemon: one bus per robot, a sample every 5 ms (and an event every 20th) until told to stop."""

    def loop() -> None:
        buses = [StateBus(session, robot).start() for robot in robots]
        try:
            for seq in range(20_000):  # bounded: 100 s at most, far past any test timeout
                if stop.wait(0.005):
                    return
                for bus in buses:
                    bus.publish_state(snapshot(bus.robot, seq, Mode.MOVING))
                    if seq % 20 == 0:
                        bus.publish_event(event(EventKind.MODE, to="moving", seq=seq))
        finally:
            for bus in buses:
                bus.close()

    t = threading.Thread(target=loop, name="fake-daemon")
    t.start()
    return t


@pytest.fixture
def daemon(open_sessions: Callable[..., zenoh.Session]) -> Iterator[str]:
    """The endpoint of a session publishing robots alpha and beta side by side."""
    ep = endpoint(free_port())
    stop = threading.Event()
    t = publish_until(stop, open_sessions(listen=(ep,)), ("alpha", "beta"))
    yield ep
    stop.set()
    t.join(timeout=30)


def watch(daemon: str, *argv: str) -> list[str]:
    out = io.StringIO()
    assert run(parse(["watch", "--connect", daemon, *argv]), out=out) == 0
    return out.getvalue().splitlines()


def test_watch_prints_count_lines_and_exits(daemon: str) -> None:
    lines = watch(daemon, "--robot", "alpha", "--max-rate", "0", "--count", "30")
    assert len(lines) == 30
    states = [ln for ln in lines if " EVENT " not in ln]
    events = [ln for ln in lines if " EVENT " in ln]
    assert states and all(" alpha " in ln and "moving" in ln and "x=   12.00" in ln for ln in states)
    assert all("EVENT mode" in ln and "to=moving" in ln for ln in events)
    # Sequence numbers go up: the lines are samples in the order they were published.
    seqs = [int(ln.split("#")[1].split()[0]) for ln in states]
    assert seqs == sorted(seqs)


def test_watch_json_prints_the_payloads(daemon: str) -> None:
    docs = [json.loads(ln) for ln in watch(daemon, "--robot", "alpha", "--count", "3", "--json")]
    assert len(docs) == 3 and all(d["robot"] == "alpha" for d in docs)


def test_watch_follows_only_the_robot_it_is_asked_for(daemon: str) -> None:
    lines = watch(daemon, "--robot", "beta", "--max-rate", "0", "--count", "40")
    assert len(lines) == 40
    assert all(" beta " in ln for ln in lines) and not any("alpha" in ln for ln in lines)


def test_watch_max_rate_thins_a_fast_stream(daemon: str) -> None:
    # The stream runs at up to 200 Hz; at --max-rate 5 consecutive printed samples must be many ticks apart.
    lines = [ln for ln in watch(daemon, "--robot", "alpha", "--max-rate", "5", "--count", "4")
             if " EVENT " not in ln]
    seqs = [int(ln.split("#")[1].split()[0]) for ln in lines]
    assert all(b - a > 1 for a, b in itertools.pairwise(seqs))


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--robot", "a/b"], "robot"),
        (["--connect", "nowhere"], "connect[0]"),
        (["--count", "0"], "--count"),
        (["--max-rate", "-1"], "max_rate"),
    ],
)
def test_watch_refuses_bad_arguments(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str],
) -> None:
    assert run(parse(["watch", *argv])) == 2
    assert message in capsys.readouterr().err


WATCH_MAIN = """
import argparse, sys
from service.bus import add_parser
p = argparse.ArgumentParser(prog="hexapod")
add_parser(p.add_subparsers(dest="command", required=True))
args = p.parse_args(sys.argv[1:])
sys.exit(args.func(args))
"""


def test_ctrl_c_ends_watch_cleanly(daemon: str) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-c", WATCH_MAIN, "watch", "--robot", "alpha", "--connect", daemon],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()  # blocks until the watcher is really following the stream
        assert " alpha " in first
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
