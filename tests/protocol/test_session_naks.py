"""HostSession's NAK matching: a refusal comes back with the message it refused and its tag, across the u16
sequence wrap, and an old session's refusals are not this one's (tests/protocol/pair.py's simulated MCU).
"""

from __future__ import annotations

import math

import pytest

from protocol import CODECS, Enable, HostSession, Nak, NakReason, Refused, SessionEvent, SessionState, Setpoint, codec
from tests.protocol.pair import Pair
from tests.protocol.session_helpers import ZERO

OUT_OF_REACH = (0.0, 0.0, 0.0, 0.0, 0.0, math.radians(120))


def refusals(events: list[SessionEvent]) -> list[Refused]:
    assert all(isinstance(e, Refused) for e in events), events
    return [e for e in events if isinstance(e, Refused)]


@pytest.mark.parametrize("name", CODECS)
def test_a_nak_comes_back_with_the_message_it_refused_and_its_tag(name: str) -> None:
    p = Pair(name)
    p.start()
    s = p.session
    first = s.send(Setpoint(ZERO), tag="not enabled yet")
    ok = s.send(Enable(), tag="enable")
    far = Setpoint(OUT_OF_REACH)
    second = s.send(far, tag=("goal", 7))
    events = p.exchange(first + ok + second)
    assert [type(e) for e in events] == [Refused, Refused]
    r1, r2 = events
    assert isinstance(r1, Refused) and isinstance(r2, Refused)
    assert r1.nak.reason is NakReason.NOT_ENABLED and r1.tag == "not enabled yet"
    assert r1.message is not None and isinstance(r1.message, Setpoint)
    assert r2.nak.reason is NakReason.OUT_OF_RANGE and r2.tag == ("goal", 7) and r2.message == far
    assert s.stats.naks == 2


def test_a_duplicated_nak_is_reported_again() -> None:
    p = Pair()
    p.start()
    nak = p.to_mcu(p.session.send(Setpoint(ZERO), tag="x"))
    assert [e.tag for e in refusals(p.session.receive(nak + nak))] == ["x", "x"]


def test_naks_match_the_right_frame_after_the_seq_wraps() -> None:
    p = Pair(history=8)
    p.start()
    s = p.session
    while s.last_seq != 65533:
        s.send(Enable())  # never delivered: only the numbering matters
    seqs = []
    for i in range(4):
        s.send(Setpoint(ZERO), tag=i)
        seqs.append(s.last_seq)
    assert seqs == [65534, 65535, 0, 1]
    enc = p.encoder
    naks = b"".join(enc.encode(Nak(0x15, seq, NakReason.NOT_ENABLED), 9) for seq in (65535, 0, 1, 65534))
    assert [e.tag for e in refusals(s.receive(naks))] == [1, 2, 3, 0]
    # A NAK of a frame beyond the history, or of another type than the one sent with that seq, is not matched.
    beyond = enc.encode(Nak(0x15, 65000, NakReason.NOT_ENABLED), 10)
    other_type = enc.encode(Nak(0x13, 0, NakReason.NOT_CONFIGURED), 11)
    assert [(e.message, e.tag) for e in refusals(s.receive(beyond + other_type))] == [(None, None)] * 2


def test_a_nak_while_awaiting_the_reply_is_a_refusal_of_the_old_session() -> None:
    s = HostSession()
    s.hello()
    enc = codec("binary")[1]
    assert s.receive(enc.encode(Nak(0x15, 40, NakReason.NOT_ENABLED), 3)) == []
    assert s.stats.ignored_frames == 1 and s.state is SessionState.AWAITING_REPLY
