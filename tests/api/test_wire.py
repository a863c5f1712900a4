"""The channel's definitions (`service.api.wire`): the calls, the messages, exceptions, and the version hello.

What crosses is plain data: every call's reply and every refusal is checked with `encode_plain`, which refuses
anything else, and read back in a process that then has not imported numpy.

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

import numpy as np
import pytest

from kinematics import ForwardKinematicsDiverged, Geometry, UnreachablePose
from service.api.client import RemoteController
from service.api.contract import Refusal, RemoteError
from service.api.snapshots import encode_plain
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
    Message,
    Ping,
    Pong,
    SetLogging,
    VersionMismatch,
    WorkerConfig,
    WorkerSetup,
    check_hello,
    encode_hello,
    pack_exception,
    read_hello,
    read_message,
    send_hello,
    send_message,
    unpack_exception,
)
from service.daemon.http_process import worker_setup
from service.daemon.local import answers
from service.daemon.refusals import refusal
from service.model import (
    ControllerError,
    CoreUnavailable,
    FaultLatched,
    GoalAccepted,
    NotConnected,
    NotEnabled,
    Superseded,
)
from service.trajectory import GoalTooFast, InvalidGoal, InvalidLimits, PathRefused
from tests.api.conftest import Trap, trap_frame

NEWER = Hello("9.9.9", CHANNEL)
HOME = {"x": 0.0, "y": 0.0, "z": 153.0, "roll": 0.0, "pitch": 0.0, "yaw": 0.0}


class _Controller:
    """A controller whose commands are noted, and whose goals are accepted with numpy numbers in them."""

    robot = "r"
    geometry = Geometry.default()

    def __init__(self) -> None:
        self.calls: list[tuple[str, Any]] = []

    def add_listener(self, **_: Any) -> Any:
        return lambda: None

    async def enable(self) -> None:
        self.calls.append(("enable", None))

    async def submit_goal(self, pose: Any, *, duration: float | None = None, relative: bool = False) -> GoalAccepted:
        self.calls.append(("submit_goal", (pose, duration, relative)))
        return GoalAccepted("g-1", np.float64(0.75))


async def _render() -> tuple[bytes, str]:
    return b"page", "text/plain"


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
    assert {"read_events", "enable", "disable", "stop", "reset", "submit_goal", "inverse_kinematics",
            "forward_kinematics", "render_metrics"} == CALLS
    # Both ends have every one: the HTTP process's client, and what answers it in the daemon.
    assert all(callable(getattr(RemoteController, name, None)) for name in CALLS)
    table = answers(_Controller(), _render)  # type: ignore[arg-type]
    assert set(table) == CALLS and table["render_metrics"] is _render


async def test_the_daemon_answers_calls_in_plain_data_and_builds_the_pose_itself() -> None:
    controller = _Controller()
    table = answers(controller, _render)  # type: ignore[arg-type]
    await table["enable"]()
    accepted = await table["submit_goal"](pose={**HOME, "x": 5.0, "yaw": 90.0}, duration=None, relative=True)
    assert accepted == {"id": "g-1", "duration": 0.75} and type(accepted["duration"]) is float
    (_, (pose, duration, relative)) = controller.calls[1]
    assert controller.calls[0] == ("enable", None) and (duration, relative) == (None, True)
    assert pose.position.tolist() == pytest.approx([0.005, 0.0, 0.153]) and pose.rpy[2] == pytest.approx(np.pi / 2)
    inverse = await table["inverse_kinematics"](pose={**HOME, "roll": 2.0})
    forward = await table["forward_kinematics"](drive_angles=inverse["drive_angles"], seed=None)
    assert forward["pose"]["roll"] == pytest.approx(2.0, abs=1e-6) and forward["residual_mm"] < 1e-6
    assert len(inverse["joints"]) == 6 and all(len(arm) == 3 for arm in inverse["joints"])
    for reply in (accepted, inverse, forward):
        encode_plain(reply)  # raises on anything but plain data: a numpy float, an array


async def test_every_message_arrives_as_its_own_type() -> None:
    config = WorkerConfig("127.0.0.1", 0, None, "r", Geometry.default(), "info", "json", frozenset({0}))
    setup = worker_setup(config)
    assert setup.geometry["home"]["z"] == pytest.approx(153.0, abs=5.0) and setup.cpus == frozenset({0})
    messages: list[Message] = [setup, Listening(8000), Failed("no"), Call(1, "enable", {}), CallResult(1, None),
                CallError(2, pack_exception(Refusal(409, {"error": "fault_latched", "message": "x"}))), Ping(3),
                Pong(3), SetLogging("debug", "text")]
    assert {type(m) for m in messages} == set(MESSAGES) and WorkerConfig not in set[type](MESSAGES)
    async with _streams() as (reader, _writer, theirs):
        _, peer = await asyncio.open_unix_connection(sock=theirs)
        for message in messages:
            send_message(peer, message)
        received = [await read_message(reader) for _ in messages]
    assert [type(m) for m in received] == [type(m) for m in messages]
    assert received[:5] == messages[:5] and received[6:] == messages[6:]
    assert isinstance(received[0], WorkerSetup) and encode_plain(received[0].geometry)


# The refusal bodies as the API has always sent them (the keys in their order), for each cause.
REFUSALS = [
    # numpy numbers where the planner and the kinematics may put them (typed int, they are not always).
    (PathRefused("unreachable", [np.int64(2), 5], ["arm 2: rod too short", "arm 5: rod too short"],  # type: ignore[list-item]
                 np.float64(0.25)),
     422, {"error": "unreachable", "arms": [2, 5], "reasons": ["arm 2: rod too short", "arm 5: rod too short"],
           "at": 0.25, "message": "path refused (unreachable) at 0.250 of the path: arm 2: rod too short; "
                                  "arm 5: rod too short"}),
    (GoalTooFast("linear_accel_mm_s2", 0.01, np.float64(0.3)),
     422, {"error": "too_fast", "limit": "linear_accel_mm_s2", "minimum_duration": 0.3,
           "message": "duration 0.010 s is too short (fastest feasible 0.300 s): linear_accel_mm_s2 binds"}),
    (InvalidGoal("pose.x", float("nan")), 422,
     {"error": "invalid_goal", "field": "pose.x", "message": "pose.x = nan: must be finite"}),
    (UnreachablePose((np.int64(1),), ("arm 1: drive limit",)), 422,  # type: ignore[arg-type]
     {"error": "unreachable", "arms": [1], "reasons": ["arm 1: drive limit"],
      "message": "unreachable pose: arm 1: drive limit"}),
    (ForwardKinematicsDiverged("18 mm from its seed", 7, 1e-3), 422,
     {"error": "fk_diverged", "message": "forward kinematics did not converge: 18 mm from its seed"}),
    (FaultLatched("fault latched: tracking_error: arm 3"), 409,
     {"error": "fault_latched", "message": "fault latched: tracking_error: arm 3"}),
    (NotEnabled("drives off"), 409, {"error": "not_enabled", "message": "drives off"}),
    (NotConnected("link down"), 409, {"error": "not_connected", "message": "link down"}),
    (Superseded("overtaken"), 409, {"error": "superseded", "message": "overtaken"}),
    (ControllerError(), 409, {"error": "controller_error", "message": "ControllerError"}),
    (CoreUnavailable("wedged"), 503, {"error": "core_unavailable", "message": "wedged"}),
]


@pytest.mark.parametrize(("exc", "status", "detail"), REFUSALS, ids=lambda v: type(v).__name__)
def test_refusals_cross_as_their_status_and_body_in_plain_data(
    exc: Exception, status: int, detail: dict[str, Any]
) -> None:
    answer = refusal(exc)
    assert answer is not None
    encode_plain(answer.detail)  # no numpy number left, though the exception held some
    back = unpack_exception(pickle.loads(pickle.dumps(pack_exception(answer))))
    assert type(back) is Refusal and back.status == status and str(back) == detail["message"]
    assert list(back.detail.items()) == list(detail.items())


def test_other_errors_cross_by_name_as_classes_the_http_process_has() -> None:
    assert refusal(InvalidLimits("k", 1.0, "bad")) is None  # no refusal: a bug, the 500 names it
    ours = unpack_exception(pack_exception(InvalidLimits("k", 1.0, "bad")))
    assert type(ours) is RemoteError and ours.kind == "InvalidLimits" and str(ours) == "motion limit 'k' = 1.0: bad"
    builtin = unpack_exception(pack_exception(KeyError("x")))
    assert type(builtin) is KeyError and str(builtin) == "'x'"
    numeric = pack_exception(ValueError("off by", np.float64(0.5)))  # a numpy number would pickle as numpy's
    assert numeric[1] == ("off by", "0.5") and encode_plain(numeric[1])

    class Foreign(Exception):
        pass

    foreign = unpack_exception(pack_exception(Foreign("deep")))
    assert type(foreign) is RuntimeError and str(foreign).endswith("Foreign: deep")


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


async def test_replies_and_refusals_unpickle_in_a_process_that_imports_no_numpy(tmp_path: Path) -> None:
    # What the HTTP process reads from the daemon, read by a process that has imported only the channel.
    table = answers(_Controller(), _render)  # type: ignore[arg-type]
    inverse = await table["inverse_kinematics"](pose={**HOME, "pitch": 3.0})
    replies = [
        worker_setup(WorkerConfig("127.0.0.1", 0, None, "r", Geometry.default(), "info", "json")),
        CallResult(1, inverse),
        CallResult(2, await table["forward_kinematics"](drive_angles=inverse["drive_angles"], seed={**HOME})),
        CallResult(3, await table["submit_goal"](pose=HOME, duration=1.0, relative=False)),
        *(CallError(4, pack_exception(refusal(exc))) for exc, _, _ in REFUSALS),  # type: ignore[arg-type]
        CallError(5, pack_exception(InvalidLimits("k", np.float64(1.0), "bad"))),
    ]
    path = tmp_path / "replies"
    path.write_bytes(pickle.dumps(replies))
    script = ("import pickle, sys; import service.api.worker; "
              f"replies = pickle.loads(open({str(path)!r}, 'rb').read()); "
              "print(len(replies), sorted(m for m in sys.modules if m.split('.')[0] in "
              "('numpy', 'scipy', 'numba', 'kinematics') or m == 'service.views'))")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == f"{len(replies)} []"
