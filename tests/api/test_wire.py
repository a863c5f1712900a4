"""The channel's definitions (`service.api.wire`): the calls, the messages, exceptions, and the version hello.

The hello's promise is that an end of another install is refused before anything it sent is unpickled. Every
test of it sends, after (or instead of) the hello, a pickle whose unpickling would create a directory, and
checks that the directory never appears: in the daemon's end here, in a real worker process below, and in a
real `HttpProcess` in test_remote.py.
"""

from __future__ import annotations

import asyncio
import contextlib
import pickle
import socket
import subprocess
import sys
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import pytest

from kinematics import Geometry, Pose, UnreachablePose
from service.api.client import RemoteController
from service.api.supervisor import answers
from service.api.wire import (
    CALLS,
    CHANNEL,
    MESSAGES,
    PACKAGE_VERSION,
    Call,
    CallError,
    CallResult,
    Failed,
    Hello,
    Listening,
    Ping,
    Pong,
    SetLogging,
    VersionMismatch,
    WorkerConfig,
    check_hello,
    encode_hello,
    pack_exception,
    read_hello,
    read_message,
    send_hello,
    send_message,
    unpack_exception,
)
from service.model import FaultLatched
from service.trajectory import GoalTooFast, InvalidGoal, PathRefused
from tests.api.conftest import Trap, trap_frame

NEWER = Hello("9.9.9", CHANNEL)


@contextlib.asynccontextmanager
async def _streams() -> AsyncIterator[tuple[asyncio.StreamReader, asyncio.StreamWriter, socket.socket]]:
    ours, theirs = socket.socketpair()
    reader, writer = await asyncio.open_unix_connection(sock=ours)
    try:
        yield reader, writer, theirs
    finally:
        writer.close()
        theirs.close()


def test_the_calls_are_the_apis_async_methods_but_state_reads() -> None:
    assert {"enable", "disable", "stop", "reset", "submit_goal", "inverse_kinematics",
                     "forward_kinematics", "render_metrics"} == CALLS
    # Both ends have every one: the HTTP process's client, and what answers it in the daemon.
    assert all(callable(getattr(RemoteController, name, None)) for name in CALLS)

    async def render() -> tuple[bytes, str]:
        return b"", "text/plain"

    class Controller:
        geometry = Geometry.default()

        def __getattr__(self, name: str) -> Any:
            return (name, "controller")

    table = answers(Controller(), render)  # type: ignore[arg-type]
    assert set(table) == CALLS and table["render_metrics"] is render
    assert table["enable"] == ("enable", "controller")
    assert table["inverse_kinematics"].__self__.geometry is Controller.geometry  # type: ignore[attr-defined]


async def test_every_message_arrives_as_its_own_type() -> None:
    config = WorkerConfig("127.0.0.1", 0, None, "r", Geometry.default(), "info", "json", frozenset({0}))
    messages = [config, Listening(8000), Failed("no"), Call(1, "enable", {}), CallResult(1, None),
                CallError(2, pack_exception(FaultLatched("x"))), Ping(3), Pong(3), SetLogging("debug", "text")]
    assert {type(m) for m in messages} == set(MESSAGES)
    async with _streams() as (reader, _writer, theirs):
        _, peer = await asyncio.open_unix_connection(sock=theirs)
        for message in messages:
            send_message(peer, message)
        received = [await read_message(reader) for _ in messages]
    assert [type(m) for m in received] == [type(m) for m in messages]
    assert received[:5] == messages[:5] and received[6:] == messages[6:]


@pytest.mark.parametrize(
    "exc",
    [
        PathRefused("unreachable", [2, 5], ["arm 2: rod too short", "arm 5: rod too short"], 0.25),
        GoalTooFast("linear_accel_mm_s2", 0.01, 0.3),
        InvalidGoal("pose.x", float("nan")),
        UnreachablePose((1,), ("arm 1: drive limit",)),
        FaultLatched("fault latched: tracking_error: arm 3"),
    ],
    ids=lambda exc: type(exc).__name__,
)
def test_exceptions_cross_with_their_type_message_and_fields(exc: Exception) -> None:
    back = unpack_exception(pickle.loads(pickle.dumps(pack_exception(exc))))
    assert type(back) is type(exc) and str(back) == str(exc)
    assert {k: repr(v) for k, v in vars(back).items()} == {k: repr(v) for k, v in vars(exc).items()}


# ----------------------------------------------------------------------------------------------------- hellos


async def test_hellos_of_one_install_agree() -> None:
    async with _streams() as (reader, _writer, theirs):
        _, peer = await asyncio.open_unix_connection(sock=theirs)
        send_hello(peer)
        hello = await read_hello(reader, "the peer")
    assert hello == Hello(PACKAGE_VERSION, CHANNEL)
    check_hello(hello, "the peer")


@pytest.mark.parametrize("theirs", [NEWER, Hello(PACKAGE_VERSION, "3.0123456789ab")], ids=["version", "channel"])
async def test_a_hello_of_another_install_is_refused_naming_both_and_what_follows_is_not_read(
    tmp_path: Path, theirs: Hello
) -> None:
    trap = tmp_path / "unpickled"
    async with _streams() as (reader, _writer, peer):
        peer.sendall(encode_hello(theirs) + trap_frame(trap))
        hello = await read_hello(reader, "the HTTP process (pid 42)")
        assert hello == theirs
        with pytest.raises(VersionMismatch) as refused:
            check_hello(hello, "the HTTP process (pid 42)")
    message = str(refused.value)
    assert f"the HTTP process (pid 42) runs {theirs}" in message
    assert f"this process hexapod {PACKAGE_VERSION} (channel {CHANNEL})" in message
    assert "restart the daemon" in message
    assert not trap.exists()


@pytest.mark.parametrize("padding", [0, 10_000], ids=["pickle", "long pickle"])
async def test_a_pickle_where_the_hello_belongs_is_refused_unread(tmp_path: Path, padding: int) -> None:
    # What a daemon or worker from before version checks sends first.
    trap = tmp_path / "unpickled"
    body = pickle.dumps((Trap(trap), "x" * padding))
    async with _streams() as (reader, _writer, peer):
        peer.sendall(len(body).to_bytes(4, "big") + body)
        with pytest.raises(ConnectionError, match="sent no hello first"):
            await read_hello(reader, "the daemon")
    assert not trap.exists()


def _worker(*, send: bytes) -> tuple[int, bytes]:
    """A real worker process, this test as its daemon: send ``send``, then read all it sends until it exits."""
    ours, theirs = socket.socketpair()
    snapshots, snapshots_theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    fds = [theirs.fileno(), snapshots_theirs.fileno()]
    with ours, snapshots:
        process = subprocess.Popen([sys.executable, "-m", "service.api.worker", *map(str, fds)], pass_fds=fds,
                                   stderr=subprocess.DEVNULL)
        theirs.close()
        snapshots_theirs.close()
        ours.sendall(send)
        ours.settimeout(120.0)
        received = b""
        while chunk := ours.recv(4096):
            received += chunk
        return process.wait(timeout=60), received


def test_a_worker_refuses_a_daemon_of_another_install_and_says_which_it_is(tmp_path: Path) -> None:
    trap = tmp_path / "unpickled"
    code, received = _worker(send=encode_hello(NEWER) + trap_frame(trap))
    assert code == 3 and not trap.exists()
    # Its own hello, so that the daemon can log both versions; nothing after it.
    assert received == encode_hello(Hello(PACKAGE_VERSION, CHANNEL))


def test_a_worker_refuses_a_daemon_from_before_hellos_and_sends_it_nothing(tmp_path: Path) -> None:
    # Such a daemon would try to unpickle the worker's hello: silence, and it sees a worker exit at start-up.
    trap = tmp_path / "unpickled"
    code, received = _worker(send=trap_frame(trap))
    assert code == 3 and received == b"" and not trap.exists()


def test_kinematics_calls_carry_poses_and_solutions_without_numba_on_the_reading_side(tmp_path: Path) -> None:
    # What a kinematics call's reply holds crosses to a process that has not loaded the solvers.
    from kinematics import inverse

    geometry = Geometry.default()
    solution = inverse(geometry, Pose.from_xyzrpy(0.0, 0.0, geometry.home.position[2], 0.0, 0.1, 0.0))
    path = tmp_path / "reply"
    path.write_bytes(pickle.dumps(CallResult(1, solution)))
    script = (f"import pickle, sys; reply = pickle.loads(open({str(path)!r}, 'rb').read()); "
              "print(len(reply.value.drive_angles), 'numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.split() == ["6", "False"]
