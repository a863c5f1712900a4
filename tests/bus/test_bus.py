"""StateBus over real Zenoh sessions on loopback: payloads, decimation, events, queryable, isolation."""

from __future__ import annotations

import json
import logging
import math
import threading
from collections.abc import Callable

import pytest
import zenoh

from service.bus import BusConfigError, InvalidRobotName, StateBus, attach
from service.model import Event, EventKind, Mode, StateSnapshot
from tests.bus.conftest import (
    COMMANDED_XYZRPY,
    MEASURED_XYZRPY,
    WAIT_S,
    Collector,
    event,
    snapshot,
    wait_until,
)
from tests.net import endpoint, free_port


def expected_pose(xyzrpy: tuple[float, ...]) -> dict[str, float]:
    x, y, z, roll, pitch, yaw = xyzrpy
    return {"x": x * 1e3, "y": y * 1e3, "z": z * 1e3,
            "roll": roll * 180 / math.pi, "pitch": pitch * 180 / math.pi, "yaw": yaw * 180 / math.pi}


def assert_pose(got: dict[str, float], xyzrpy: tuple[float, ...]) -> None:
    want = expected_pose(xyzrpy)
    assert set(got) == set(want)
    for k, v in want.items():
        assert got[k] == pytest.approx(v, abs=1e-9), k


def started_bus(session: zenoh.Session, robot: str = "alpha", decimation: int = 1) -> StateBus:
    return StateBus(session, robot, decimation=decimation).start()


def test_state_sample_has_the_documented_fields_in_mm_and_degrees(
    pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    pub, sub = pair
    got = Collector()
    sub.declare_subscriber("hexapod/alpha/state", got)
    with started_bus(pub) as bus:
        wait_until(lambda: bus.has_subscribers, what="the subscriber to be routed")
        bus.publish_state(snapshot(sequence=41))
        [(key, d)] = got.take(1)

    assert key == "hexapod/alpha/state"
    assert set(d) == {"robot", "stamp", "mcu_time_us", "sequence", "mode", "measured", "commanded", "tracking_error"}
    assert (d["robot"], d["sequence"], d["mode"]) == ("alpha", 41, "moving")
    assert d["stamp"] == pytest.approx(1_700_000_000.082)
    assert_pose(d["measured"]["pose"], MEASURED_XYZRPY)
    assert_pose(d["commanded"]["pose"], COMMANDED_XYZRPY)
    assert d["measured"]["drive_angles"] == pytest.approx([10.0, -20.0, 30.0, -40.0, 50.0, -60.0])
    assert d["tracking_error"] == pytest.approx(0.75)


def test_decimation_publishes_every_nth_and_events_are_never_decimated(
    pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    pub, sub = pair
    states, events = Collector(), Collector()
    sub.declare_subscriber("hexapod/alpha/state", states)
    sub.declare_subscriber("hexapod/alpha/events", events)
    with started_bus(pub, decimation=4) as bus:
        wait_until(lambda: bus.has_subscribers, what="the subscriber to be routed")
        for seq in range(20):
            bus.publish_state(snapshot(sequence=seq))
            bus.publish_event(event(EventKind.MODE, seq=seq))
        got_states = states.take(5)
        got_events = events.take(20)
        late = states.drain() + events.drain()
        assert bus.latest is not None and bus.latest.sequence == 19
        assert bus.stats.states_seen == 20 and bus.stats.states_published == 5
        assert bus.stats.events_published == 20 and bus.stats.publish_errors == 0

    assert [d["sequence"] for _, d in got_states] == [0, 4, 8, 12, 16]
    assert [d["seq"] for _, d in got_events] == list(range(20))
    assert all(d["kind"] == "mode" and d["robot"] == "alpha" for _, d in got_events)
    assert late == []


def test_event_payload_converts_poses_to_mm_and_degrees(pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    pub, sub = pair
    got = Collector()
    sub.declare_subscriber("hexapod/alpha/events", got)
    from kinematics import Pose

    with started_bus(pub) as bus:
        ev = Event(EventKind.GOAL_ACCEPTED, 5.0, {"id": "g1", "pose": Pose.from_xyzrpy(*COMMANDED_XYZRPY)})
        # The state publisher's matching status says nothing of the events key: publish until one arrives.
        for _ in range(int(WAIT_S / 0.05)):
            bus.publish_event(ev)
            try:
                [(key, d)] = got.take(1, timeout=0.05)
                break
            except AssertionError:
                continue
        else:
            pytest.fail("no event arrived")
    assert key == "hexapod/alpha/events"
    assert (d["kind"], d["id"], d["stamp"], d["robot"]) == ("goal_accepted", "g1", 5.0, "alpha")
    assert_pose(d["pose"], COMMANDED_XYZRPY)


def query_state(session: zenoh.Session, robot: str) -> list[zenoh.Reply]:
    return list(session.get(f"hexapod/{robot}/state", timeout=WAIT_S))


def test_queryable_answers_with_the_latest_state(pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    pub, sub = pair
    with started_bus(pub, decimation=10) as bus:
        # Before any state: an error reply, not silence, so a client can tell "no state" from "no daemon".
        def first_reply() -> list[zenoh.Reply]:
            return query_state(sub, "alpha")

        wait_until(lambda: len(first_reply()) > 0, what="the queryable to be routed")
        [reply] = first_reply()
        assert reply.err is not None
        assert json.loads(reply.err.payload.to_bytes())["error"] == "no state yet"

        for seq in range(7):  # 1..6 are decimated away, yet the query must still see 6
            bus.publish_state(snapshot(sequence=seq, mode=Mode.ENABLED))
        [reply] = query_state(sub, "alpha")

    assert reply.ok is not None
    assert str(reply.ok.key_expr) == "hexapod/alpha/state"
    d = json.loads(reply.ok.payload.to_bytes())
    assert (d["sequence"], d["mode"], d["robot"]) == (6, "enabled", "alpha")
    assert_pose(d["measured"]["pose"], MEASURED_XYZRPY)
    # The query gets the full REST-style state, a superset of the per-tick sample.
    assert {"link", "loop", "fk", "goal", "fault"} <= set(d)
    assert d["link"]["connected"] is True


def test_two_robots_on_one_network_never_mix(open_sessions: Callable[..., zenoh.Session]) -> None:
    ep_a, ep_b = endpoint(free_port()), endpoint(free_port())
    daemon_a = open_sessions(listen=(ep_a,))
    daemon_b = open_sessions(listen=(ep_b,), connect=(ep_a,))
    watcher = open_sessions(connect=(ep_a, ep_b))
    only_a, only_b, both = Collector(), Collector(), Collector()
    watcher.declare_subscriber("hexapod/alpha/**", only_a)
    watcher.declare_subscriber("hexapod/beta/**", only_b)
    watcher.declare_subscriber("hexapod/*/state", both)
    with started_bus(daemon_a, "alpha") as bus_a, started_bus(daemon_b, "beta") as bus_b:
        wait_until(lambda: bus_a.has_subscribers and bus_b.has_subscribers, what="both buses to be routed")
        for seq in range(5):
            bus_a.publish_state(snapshot("alpha", seq))
            bus_b.publish_state(snapshot("beta", 100 + seq))
        got_both = both.take(10)
        got_a = only_a.take(5) + only_a.drain()
        got_b = only_b.take(5) + only_b.drain()
        replies_a = query_state(watcher, "alpha")
        replies_b = query_state(watcher, "beta")

    # Both streams really reached the watcher: isolation is not just one daemon being unreachable.
    assert {d["robot"] for _, d in got_both} == {"alpha", "beta"}
    assert [(k, d["robot"], d["sequence"]) for k, d in got_a] == [
        ("hexapod/alpha/state", "alpha", s) for s in range(5)
    ]
    assert [(k, d["robot"], d["sequence"]) for k, d in got_b] == [
        ("hexapod/beta/state", "beta", 100 + s) for s in range(5)
    ]
    assert [json.loads(r.ok.payload.to_bytes())["robot"] for r in replies_a if r.ok] == ["alpha"]
    assert [json.loads(r.ok.payload.to_bytes())["robot"] for r in replies_b if r.ok] == ["beta"]


class FakeController:
    """The two methods `attach` uses, with listeners called the way the control loop would."""

    def __init__(self) -> None:
        self.state_listeners: list[Callable[[StateSnapshot], None]] = []
        self.event_listeners: list[Callable[[Event], None]] = []
        self.current = snapshot(sequence=1000, mode=Mode.DISABLED)

    def snapshot(self) -> StateSnapshot:
        return self.current

    def add_listener(
        self,
        *,
        on_state: Callable[[StateSnapshot], None] | None = None,
        on_event: Callable[[Event], None] | None = None,
    ) -> Callable[[], None]:
        assert on_state is not None and on_event is not None
        self.state_listeners.append(on_state)
        self.event_listeners.append(on_event)

        def unsubscribe() -> None:
            self.state_listeners.remove(on_state)
            self.event_listeners.remove(on_event)

        return unsubscribe

    def tick(self, snap: StateSnapshot) -> None:
        self.current = snap
        for f in self.state_listeners:
            f(snap)


def test_attach_feeds_the_bus_and_serves_queries_from_the_controller(
    pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    pub, sub = pair
    ctl = FakeController()
    got = Collector()
    sub.declare_subscriber("hexapod/alpha/state", got)
    with started_bus(pub) as bus:
        detach = attach(bus, ctl)
        wait_until(lambda: bus.has_subscribers, what="the subscriber to be routed")
        wait_until(lambda: len(query_state(sub, "alpha")) > 0, what="the queryable to be routed")
        # Nothing was published yet, but the controller has a snapshot: the query reads the controller.
        [reply] = query_state(sub, "alpha")
        assert reply.ok is not None and json.loads(reply.ok.payload.to_bytes())["sequence"] == 1000
        ctl.tick(snapshot(sequence=1001))
        [(_, d)] = got.take(1)
        assert d["sequence"] == 1001

        detach()
        detach()  # idempotent
        assert ctl.state_listeners == [] and ctl.event_listeners == []
        ctl.current = snapshot(sequence=2000)
        [reply] = query_state(sub, "alpha")
        # Detached: back to the bus's own latest, the last sample the controller handed it.
        assert reply.ok is not None and json.loads(reply.ok.payload.to_bytes())["sequence"] == 1001


def test_publishing_on_a_closed_session_is_logged_not_raised(
    open_sessions: Callable[..., zenoh.Session], caplog: pytest.LogCaptureFixture,
) -> None:
    session = open_sessions(listen=(endpoint(free_port()),))
    bus = started_bus(session)
    session.close()
    with caplog.at_level(logging.WARNING, logger="service.bus"):
        for seq in range(3):
            bus.publish_state(snapshot(sequence=seq))
            bus.publish_event(event())
    # A closed session has no subscribers, so states are skipped; events are put regardless and fail.
    assert bus.stats.states_published == 0 and bus.stats.events_published == 0
    assert bus.stats.publish_errors == 3
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1  # rate-limited: the control loop must not flood the log
    assert "alpha" in warnings[0].getMessage()
    bus.close()
    bus.close()


def test_samples_are_not_serialised_until_someone_subscribes(
    pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    pub, sub = pair
    with started_bus(pub) as bus:
        for seq in range(10):
            bus.publish_state(snapshot(sequence=seq))
        assert not bus.has_subscribers
        assert bus.stats.states_seen == 10 and bus.stats.states_published == 0
        assert bus.latest is not None and bus.latest.sequence == 9  # the queryable still has it
        got = Collector()
        sub.declare_subscriber("hexapod/alpha/state", got)
        wait_until(lambda: bus.has_subscribers, what="the subscriber to be routed")
        bus.publish_state(snapshot(sequence=10))
        [(_, d)] = got.take(1)
        assert d["sequence"] == 10 and bus.stats.states_published == 1


def test_publish_from_another_thread_while_closing_never_raises(
    open_sessions: Callable[..., zenoh.Session],
) -> None:
    session = open_sessions(listen=(endpoint(free_port()),))
    bus = started_bus(session)
    errors: list[BaseException] = []

    def loop() -> None:
        try:
            for seq in range(2000):
                bus.publish_state(snapshot(sequence=seq))
        except BaseException as exc:  # the assertion below reports it
            errors.append(exc)

    t = threading.Thread(target=loop, name="fake-control-loop")
    t.start()
    bus.close()
    t.join(timeout=WAIT_S)
    assert not t.is_alive() and errors == []
    assert bus.stats.states_seen == 2000


@pytest.mark.parametrize("robot", ["", "a/b", "a*", "**", "x$y", "has space", "é", "r" * 65, None, 7])
def test_bad_robot_name_is_refused_naming_the_field(
    open_sessions: Callable[..., zenoh.Session], robot: object,
) -> None:
    session = open_sessions()
    with pytest.raises(InvalidRobotName) as info:
        StateBus(session, robot)  # type: ignore[arg-type]
    assert info.value.field == "robot"
    assert isinstance(info.value, ValueError)
    assert "robot" in str(info.value)


@pytest.mark.parametrize("decimation", [0, -1, 1.5, True])
def test_bad_decimation_is_refused(open_sessions: Callable[..., zenoh.Session], decimation: object) -> None:
    with pytest.raises(BusConfigError) as info:
        StateBus(open_sessions(), "alpha", decimation=decimation)  # type: ignore[arg-type]
    assert info.value.field == "state_decimation"
