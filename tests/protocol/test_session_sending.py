"""What HostSession sends: what it refuses to send, CONFIG while running, and a frame prepared between ticks
(prepare/commit), against the simulated MCU in memory (tests/protocol/pair.py).
"""

from __future__ import annotations

import pytest

from protocol import (
    Enable,
    Hello,
    HelloReply,
    HostSession,
    LocalProtocolError,
    Nak,
    NakReason,
    Refused,
    SessionState,
    Setpoint,
    UnknownCodecError,
)
from tests.protocol.pair import Pair
from tests.protocol.session_helpers import ZERO, decode, state_at


def test_what_the_session_refuses_to_send() -> None:
    s = HostSession()
    with pytest.raises(LocalProtocolError, match="no HELLO reply"):
        s.send(Enable())
    with pytest.raises(LocalProtocolError):
        s.configure(100, 100)
    p = Pair()
    p.start()
    with pytest.raises(LocalProtocolError, match="hello"):
        p.session.send(Hello(1, 0))
    for mcu_message in (state_at(0), Nak(0x15, 0, NakReason.NOT_ENABLED), HelloReply(1, 0, (0, 1, 0), 12, 6)):
        with pytest.raises(LocalProtocolError, match="MCU → host"):
            p.session.send(mcu_message)
    sent = p.session.stats.frames_tx
    with pytest.raises(LocalProtocolError):  # EncodeError: the seq is not used up
        p.session.send(Setpoint((0.0, 0.0, 0.0, 0.0, 0.0, 10.0)))
    assert p.session.stats.frames_tx == sent
    with pytest.raises(UnknownCodecError):
        HostSession("morse")
    with pytest.raises(ValueError, match="history"):
        HostSession(history=0)


def test_a_config_while_running_keeps_the_session_running() -> None:
    p = Pair()
    p.start(rate_hz=500)
    assert p.exchange(p.session.configure(250, 100)) == []
    assert p.session.state is SessionState.RUNNING and p.session.rate_hz == 250
    (state,) = p.states(1)
    assert not state.first and state.step_us == 4000


def test_a_prepared_frame_is_sent_as_is_when_nothing_was_sent_since() -> None:
    p = Pair()
    p.start()
    s = p.session
    seq = s.last_seq
    prepared = s.prepare(Setpoint(ZERO), tag="next tick")
    assert s.last_seq == seq and s.stats.frames_tx == 2  # not sent yet
    assert prepared.seq == (seq or 0) + 1
    data = s.commit(prepared)
    assert data is prepared.data and s.last_seq == prepared.seq
    (refused,) = p.exchange(data)
    assert isinstance(refused, Refused) and refused.tag == "next tick"


def test_a_stale_prepared_frame_is_re_encoded_with_the_current_seq() -> None:
    p = Pair()
    p.start()
    s = p.session
    prepared = s.prepare(Setpoint(ZERO), tag="late")
    p.exchange(s.send(Enable()))  # takes the seq the prepared frame was encoded with
    data = s.commit(prepared)
    (frame,) = decode("binary", data)
    assert frame.seq == prepared.seq + 1 == s.last_seq and frame.message == Setpoint(ZERO)
    assert p.exchange(data) == []  # accepted: drives enabled by then
    (state,) = p.states(1)
    assert state.state.last_setpoint_seq == frame.seq


def test_a_prepared_frame_cannot_be_sent_after_a_reset() -> None:
    p = Pair()
    p.start()
    prepared = p.session.prepare(Setpoint(ZERO))
    p.mcu.reset()
    p.exchange(p.session.send(Enable()))
    with pytest.raises(LocalProtocolError):
        p.session.commit(prepared)
