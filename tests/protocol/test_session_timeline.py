"""HostSession's timeline: the MCU's u32 clock unwrapped to one that never goes back, stale STATEs dropped, and MCU
resets noticed with the next session continuing the timeline (tests/protocol/pair.py's simulated MCU).
"""

from __future__ import annotations

import pytest

from protocol import (
    CODECS,
    Disable,
    HelloReply,
    HostSession,
    LocalProtocolError,
    McuReset,
    NakReason,
    Refused,
    SessionState,
    Setpoint,
    StateReceived,
    codec,
)
from tests.protocol.pair import Pair
from tests.protocol.session_helpers import WRAP, ZERO, state_at


def test_the_u32_clock_wrap_moves_time_forward_by_the_true_delta() -> None:
    p = Pair()
    p.mcu.advance_ns((WRAP - 3_000) * 1000)  # 3 ms before the MCU's u32 µs counter wraps (drives off: cheap)
    p.start(rate_hz=1000, watchdog_ms=20)
    states = p.states(6)
    raws = [e.state.mcu_time_us for e in states]
    assert raws == [WRAP - 1000, 0, 1000, 2000, 3000, 4000]
    assert [e.step_us for e in states] == [1000] * 6
    assert [e.time_us for e in states] == [WRAP - 1000 + 1000 * i for i in range(6)]
    assert p.session.time_us == WRAP + 4000


def test_the_wrap_when_the_last_state_is_the_counter_s_last_microsecond() -> None:
    s = running_session(WRAP - 1)
    enc = codec("binary")[1]
    (event,) = s.receive(enc.encode(state_at(5), 1))
    assert isinstance(event, StateReceived) and event.step_us == 6 and event.time_us == WRAP + 5


def running_session(raw_us: int, rate_hz: int = 1000) -> HostSession:
    """A session RUNNING whose latest STATE carried `raw_us` (hand-made frames: any clock value)."""
    s = HostSession()
    enc = codec("binary")[1]
    s.hello()
    s.receive(enc.encode(HelloReply(1, 0, (0, 1, 0), 12, 6), 0))
    s.configure(rate_hz, 100)
    (event,) = s.receive(enc.encode(state_at(raw_us), 0))
    assert isinstance(event, StateReceived) and event.time_us == raw_us
    return s


@pytest.mark.parametrize("name", CODECS)
def test_duplicated_replayed_and_reordered_states_are_dropped_and_never_move_time(name: str) -> None:
    p = Pair(name)
    p.start(rate_hz=1000, watchdog_ms=20)
    s = p.session
    a, b, c, d = (p.tick() for _ in range(4))
    got = [s.receive(x) for x in (a, a, b, a, d, c, b)]  # duplicate, replay, reorder (d before c)
    assert [len(g) for g in got] == [1, 0, 1, 0, 1, 0, 0]
    accepted = [e for g in got for e in g if isinstance(e, StateReceived)]
    assert [e.step_us for e in accepted] == [1000, 1000, 2000]
    assert s.stats.stale_frames == 4
    assert s.time_us == accepted[-1].time_us == accepted[-1].state.mcu_time_us
    (later,) = p.states(1)
    assert later.step_us == 1000


def test_a_state_half_the_clock_away_counts_as_going_back() -> None:
    s = running_session(1000)
    enc = codec("binary")[1]
    assert s.receive(enc.encode(state_at(1000 + (1 << 31)), 1)) == []
    assert s.stats.stale_frames == 1 and s.time_us == 1000
    (event,) = s.receive(enc.encode(state_at(1000 + (1 << 31) - 1), 2))
    assert isinstance(event, StateReceived) and event.step_us == (1 << 31) - 1


@pytest.mark.parametrize("name", CODECS)
def test_an_mcu_reset_is_noticed_and_the_next_session_continues_the_timeline(name: str) -> None:
    p = Pair(name)
    p.start(rate_hz=500, watchdog_ms=50)
    p.states(50)
    before = p.session.time_us
    assert before is not None and before > 100_000
    p.mcu.reset()  # its clock restarts at 0
    (reset,) = p.exchange(p.session.send(Setpoint(ZERO), tag="tick 51"))
    assert isinstance(reset, McuReset) and "HELLO_REQUIRED" in reset.reason and "Setpoint" in reset.reason
    s = p.session
    assert s.state is SessionState.IDLE and s.reply is None and s.stats.resets == 1
    with pytest.raises(LocalProtocolError):
        s.send(Setpoint(ZERO))
    p.start(rate_hz=500, watchdog_ms=50)  # the first STATE after it: raw 2000 µs, far "before" the last
    first = p.session.time_us
    assert first == before + 2000  # one period on: the timeline never goes back
    states = p.states(3)
    assert [e.step_us for e in states] == [2000] * 3 and not any(e.first for e in states)
    assert s.stats.stale_frames == 0


def test_a_new_session_on_a_live_mcu_continues_by_the_true_elapsed_time() -> None:
    p = Pair()
    p.start(rate_hz=500)
    last = p.session.time_us
    assert last is not None
    p.mcu.advance_ns(7_000_000)  # 7 ms of silence, then a new handshake on the same clock
    first = p.start(rate_hz=500)
    assert first.step_us == 9000 and first.time_us == last + 9000


def test_a_reset_while_awaiting_the_first_state_is_a_reset_not_a_refused_config() -> None:
    p = Pair()
    p.exchange(p.session.hello())
    p.mcu.reset()
    (event,) = p.exchange(p.session.configure(500, 50))
    assert isinstance(event, McuReset) and p.session.state is SessionState.IDLE


def test_more_hello_required_after_the_reset_are_refusals() -> None:
    p = Pair()
    p.start()
    p.mcu.reset()
    a = p.to_mcu(p.session.send(Disable(), tag=1))
    b = p.to_mcu(p.session.send(Disable(), tag=2))
    events = p.session.receive(a + b)
    assert isinstance(events[0], McuReset)
    assert isinstance(events[1], Refused) and events[1].tag == 2 and events[1].nak.reason is NakReason.HELLO_REQUIRED
