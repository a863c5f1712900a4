"""`FaultProxy` over real loopback sockets: a test-side upstream (a byte source and sink) and a client."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import pytest

from service.sim.proxy import FaultProxy, LineFaults, ProxyError
from service.sim.wirefaults import Line, Stream

WAIT_S = 10.0
END = b"END\x00"


@dataclass
class Wire:
    """One connection through the proxy: the test holds both ends."""

    proxy: FaultProxy
    client: socket.socket
    upstream: socket.socket


@pytest.fixture
def wire() -> Iterator[Callable[..., Wire]]:
    made: list[tuple[FaultProxy, socket.socket, socket.socket, socket.socket]] = []

    def connect(**kwargs: object) -> Wire:
        listener = socket.create_server(("127.0.0.1", 0))
        listener.settimeout(WAIT_S)
        proxy = FaultProxy(listener.getsockname()[:2], **kwargs).start()  # type: ignore[arg-type]
        client = socket.create_connection(proxy.address, timeout=WAIT_S)
        upstream, _ = listener.accept()
        upstream.settimeout(WAIT_S)
        made.append((proxy, client, upstream, listener))
        return Wire(proxy, client, upstream)

    yield connect
    for proxy, *socks in made:
        proxy.stop()
        for s in socks:
            s.close()


def frame(seq: int) -> bytes:
    """A test frame: no zero byte inside, one at the end, as a COBS frame."""
    return f"F{seq:06d}".encode() + b"\x00"


def read_until(sock: socket.socket, marker: bytes) -> bytes:
    """Everything `sock` receives up to and including `marker` (bounded by WAIT_S)."""
    got = bytearray()
    deadline = time.monotonic() + WAIT_S
    while not got.endswith(marker):
        assert time.monotonic() < deadline, f"no {marker!r} within {WAIT_S} s ({len(got)} bytes)"
        chunk = sock.recv(65536)
        assert chunk, "connection closed early"
        got += chunk
    return bytes(got)


def read_exactly(sock: socket.socket, n: int) -> bytes:
    got = bytearray()
    deadline = time.monotonic() + WAIT_S
    while len(got) < n:
        assert time.monotonic() < deadline, f"{len(got)} of {n} bytes within {WAIT_S} s"
        chunk = sock.recv(min(65536, n - len(got)))
        assert chunk, "connection closed early"
        got += chunk
    return bytes(got)


def eventually(predicate: Callable[[], bool], what: str) -> None:
    deadline = time.monotonic() + WAIT_S
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.005)


def send_frames(sock: socket.socket, seqs: range, gap_s: float = 0.0002) -> None:
    """One write per frame, a little apart, so most chunks the proxy reads are one frame."""
    for seq in seqs:
        sock.sendall(frame(seq))
        time.sleep(gap_s)


def seqs_of(data: bytes) -> list[int]:
    return [int(f[1:]) for f in data.split(b"\x00") if f.startswith(b"F")]


def test_clean_forwarding_is_byte_exact_both_ways(wire: Callable[..., Wire]) -> None:
    w = wire()
    rng = np.random.default_rng(1)
    down, up = rng.bytes(300_000), rng.bytes(300_000)
    # Both directions at once, from two threads: neither end waits for the other to read.
    sender = threading.Thread(target=w.client.sendall, args=(up,))
    sender.start()
    w.upstream.sendall(down)
    assert read_exactly(w.client, len(down)) == down
    assert read_exactly(w.upstream, len(up)) == up
    sender.join()
    stats = w.proxy.stats()
    assert stats.connections == 1
    assert stats.down.bytes == len(down) and stats.up.bytes == len(up)
    for line in (stats.down, stats.up):
        assert line.chunks > 0
        assert (line.duplicated, line.dropped, line.bits_flipped, line.stalls, line.replays) == (0, 0, 0, 0, 0)


def test_duplicated_chunks_are_about_as_asked_and_in_order(wire: Callable[..., Wire]) -> None:
    w = wire(seed=7, down=LineFaults(dup=0.1))
    send_frames(w.upstream, range(2000))
    w.proxy.set_faults("down", dup=0.0)
    w.upstream.sendall(END)
    seqs = seqs_of(read_until(w.client, END))
    # A chunk of several frames comes twice as a block: the first copies are the stream, in order.
    assert list(dict.fromkeys(seqs)) == list(range(2000))
    counts = np.bincount(seqs, minlength=2000)
    assert set(counts) <= {1, 2}, "every frame arrives, once or twice"
    assert 0.06 < np.mean(counts == 2) < 0.14
    stats = w.proxy.stats().down
    assert 0.06 < stats.duplicated / stats.chunks < 0.14
    assert stats.dropped == 0 and stats.bits_flipped == 0


def test_dropped_chunks_are_about_as_asked(wire: Callable[..., Wire]) -> None:
    w = wire(seed=3, up=LineFaults(drop=0.05))
    send_frames(w.client, range(2000))
    w.proxy.set_faults("up", drop=0.0)
    w.client.sendall(END)
    seqs = seqs_of(read_until(w.upstream, END))
    assert sorted(set(seqs)) == seqs, "no frame twice, and the rest in order"
    lost = 1 - len(seqs) / 2000
    assert 0.02 < lost < 0.08
    stats = w.proxy.stats().up
    assert 0.02 < stats.dropped / stats.chunks < 0.08
    assert stats.duplicated == 0


def test_bit_flips_are_counted_exactly(wire: Callable[..., Wire]) -> None:
    w = wire(seed=5, down=LineFaults(flip=1e-3))
    sent = np.random.default_rng(2).bytes(200_000)
    w.upstream.sendall(sent)
    got = read_exactly(w.client, len(sent))
    diff = np.frombuffer(sent, np.uint8) ^ np.frombuffer(got, np.uint8)
    flipped = int(np.unpackbits(diff).sum())
    assert flipped == w.proxy.stats().down.bits_flipped
    assert 1300 < flipped < 1900, "1e-3 of 1.6 Mbit"
    assert w.proxy.stats().up.bits_flipped == 0


def test_a_stall_holds_the_direction_then_delivers_everything_in_order(wire: Callable[..., Wire]) -> None:
    w = wire()
    w.proxy.stall("down", 1.5)
    data = b"".join(frame(i) for i in range(100))
    w.upstream.sendall(data)
    eventually(lambda: w.proxy.stats().down.bytes == len(data), "the proxy to read the stalled bytes")
    w.client.setblocking(False)
    with pytest.raises(BlockingIOError):
        w.client.recv(1)  # read by the proxy, and held
    w.client.setblocking(True)
    w.client.settimeout(WAIT_S)
    # The other direction flows meanwhile.
    w.client.sendall(b"ping\x00")
    assert read_exactly(w.upstream, 5) == b"ping\x00"
    assert read_exactly(w.client, len(data)) == data
    assert w.proxy.stats().down.stalls == 1


def test_periodic_stalls_lose_nothing(wire: Callable[..., Wire]) -> None:
    w = wire(up=LineFaults(stall_s=0.05, stall_every_s=0.15))
    send_frames(w.client, range(400), gap_s=0.002)
    w.client.sendall(END)
    assert seqs_of(read_until(w.upstream, END)) == list(range(400))
    assert w.proxy.stats().up.stalls >= 2


def test_replay_resends_one_old_whole_frame_at_a_frame_boundary(wire: Callable[..., Wire]) -> None:
    w = wire()
    send_frames(w.upstream, range(50), gap_s=0.005)
    half = frame(50)[:4]
    w.upstream.sendall(half)
    eventually(lambda: w.proxy.stats().down.bytes == 50 * len(frame(0)) + len(half), "the half frame")
    replayed = w.proxy.replay_old("down", age_s=0.1)
    assert replayed is not None and replayed.age_s > 0
    old = seqs_of(replayed.frame)
    assert len(old) == 1 and old[0] < 50 and replayed.frame == frame(old[0])
    w.upstream.sendall(frame(50)[4:])
    send_frames(w.upstream, range(51, 55))
    w.upstream.sendall(END)
    # Not inside frame 50, which was half sent: right after it, whole.
    assert seqs_of(read_until(w.client, END)) == [*range(51), old[0], *range(51, 55)]
    assert w.proxy.stats().down.replays == 1


def test_replay_with_nothing_seen_yet_is_none_and_needs_a_running_proxy(wire: Callable[..., Wire]) -> None:
    w = wire()
    assert w.proxy.replay_old("up", age_s=1.0) is None
    assert w.proxy.stats().up.replays == 0
    idle = FaultProxy(("127.0.0.1", 9))
    with pytest.raises(ProxyError):
        idle.replay_old()
    with pytest.raises(ProxyError):
        _ = idle.address


def test_settings_are_checked() -> None:
    with pytest.raises(ValueError, match="probability"):
        LineFaults(dup=1.5)
    with pytest.raises(ValueError, match="seconds"):
        LineFaults(stall_s=-1.0)
    with FaultProxy(("127.0.0.1", 9)) as proxy:
        with pytest.raises(ValueError, match="direction"):
            proxy.stall("sideways", 0.1)
        with pytest.raises(ValueError, match="unknown fault fields"):
            proxy.set_faults("down", jitter=0.1)
        assert proxy.set_faults("down", flip=1e-4) == LineFaults(flip=1e-4)
        proxy.clear_faults()
        assert proxy.faults("down") == LineFaults()


def test_a_hang_up_on_either_side_ends_the_other(wire: Callable[..., Wire]) -> None:
    w = wire()
    w.upstream.sendall(b"last\x00")
    w.upstream.close()
    assert read_exactly(w.client, 5) == b"last\x00"
    assert w.client.recv(1) == b"", "the client sees the upstream's end"


def test_a_client_with_no_upstream_is_closed() -> None:
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
    with FaultProxy(("127.0.0.1", port)) as proxy, socket.create_connection(proxy.address, timeout=WAIT_S) as c:
        assert c.recv(1) == b""
        assert proxy.stats().connections == 0


def test_a_replay_waits_for_the_boundary_across_chunks() -> None:
    # The pure stream: the copy never lands inside a frame, however the chunks are cut.
    line = Line(LineFaults(), np.random.default_rng(0))
    stream = Stream()
    stream.take(line, b"AB\x00CD", now=0.0)
    stream.take(line, b"E\x00", now=1.0)
    stream.take(line, b"GH", now=2.0)
    replayed = stream.replay(line, age_s=1.9, now=2.0)
    assert replayed is not None and replayed.frame == b"AB\x00" and replayed.age_s == 2.0
    stream.take(line, b"I", now=2.1)
    stream.take(line, b"\x00JK\x00", now=2.2)
    assert bytes(stream.out) == b"AB\x00CDE\x00GHI\x00AB\x00JK\x00"


def test_hexapod_proxy_relays_with_its_faults_until_sigint() -> None:
    with socket.create_server(("127.0.0.1", 0)) as listener:
        listener.settimeout(60)
        port = listener.getsockname()[1]
        argv = [sys.executable, "-m", "service.cli", "proxy", "--listen", "127.0.0.1:0",
                "--upstream", f"127.0.0.1:{port}", "--direction", "up", "--flip", "0.01", "--seed", "4"]
        with subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
            try:
                assert proc.stdout is not None and proc.stderr is not None
                url = proc.stdout.readline().decode().strip()  # printed once it listens
                assert url.startswith("socket://127.0.0.1:"), (url, proc.stderr.read() if proc.poll() else "")
                host, _, proxy_port = url.removeprefix("socket://").rpartition(":")
                with socket.create_connection((host, int(proxy_port)), timeout=WAIT_S) as client:
                    upstream, _ = listener.accept()
                    with upstream:
                        upstream.settimeout(WAIT_S)
                        sent = bytes(range(256)) * 100
                        upstream.sendall(sent)
                        assert read_exactly(client, len(sent)) == sent, "down is clean: --direction up"
                        client.sendall(sent)
                        damaged = read_exactly(upstream, len(sent))
                        assert damaged != sent and len(damaged) == len(sent), "up has its bits flipped"
                proc.send_signal(signal.SIGINT)
                assert proc.wait(timeout=WAIT_S) == 0
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
