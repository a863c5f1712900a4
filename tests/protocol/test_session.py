"""HostSession, the host's protocol state machine, against the simulated MCU in memory (tests/protocol/pair.py)."""

from __future__ import annotations

import itertools
import math
import random
from binascii import crc_hqx
from functools import cache

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocol import (
    CODECS,
    PROTOCOL_VERSION,
    ChannelMismatch,
    ConfigRefused,
    Decoder,
    Disable,
    Enable,
    FaultCode,
    Frame,
    HandshakeFailed,
    Hello,
    HelloReply,
    HostSession,
    LocalProtocolError,
    McuReset,
    Nak,
    NakReason,
    Refused,
    SessionEvent,
    SessionState,
    Setpoint,
    State,
    StateReceived,
    Synced,
    UnknownCodecError,
    VersionMismatch,
    cobs_encode,
    codec,
)
from service.sim.device import DEVICE_PROTOCOL_VERSION, FIRMWARE_VERSION
from tests.protocol.pair import Pair

WRAP = 1 << 32
ZERO = (0.0,) * 6
OUT_OF_REACH = (0.0, 0.0, 0.0, 0.0, 0.0, math.radians(120))


def decode(name: str, data: bytes) -> list[Frame]:
    decoder = codec(name)[0]
    decoder.feed(data)
    return list(decoder)


def raw_frame(type_byte: int, seq: int, payload: bytes) -> bytes:
    """A binary frame with any type byte (the encoder only writes this major's)."""
    body = bytes([type_byte]) + seq.to_bytes(2, "little") + payload
    return cobs_encode(body + crc_hqx(body, 0xFFFF).to_bytes(2, "little")) + b"\x00"


def state_at(raw_us: int) -> State:
    return State(raw_us, 0, (2048, 2048, 2048, 2048, 2048, 2048), False, False, FaultCode.NONE)


def refusals(events: list[SessionEvent]) -> list[Refused]:
    assert all(isinstance(e, Refused) for e in events), events
    return [e for e in events if isinstance(e, Refused)]


# --- handshake -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", CODECS)
def test_handshake_then_state_flows_on_the_mcu_clock(name: str) -> None:
    p = Pair(name)
    s = p.session
    assert s.state is SessionState.IDLE and s.reply is None and s.time_us is None and s.last_seq is None
    hello = s.hello()
    assert [f.message for f in decode(name, hello)] == [Hello(*PROTOCOL_VERSION)]
    assert s.state is SessionState.AWAITING_REPLY and s.last_seq == 0
    (synced,) = p.exchange(hello)
    assert synced == Synced(HelloReply(*DEVICE_PROTOCOL_VERSION, FIRMWARE_VERSION, 12, 6))
    assert s.state is SessionState.SYNCED and s.reply == synced.reply
    config = s.configure(250, 40)
    assert decode(name, config)[0].seq == 1 and s.last_seq == 1 and s.rate_hz == 250
    assert s.state is SessionState.AWAITING_STATE
    assert p.exchange(config) == []
    first, *rest = p.states(4)
    assert first.first and first.step_us == 0 and first.time_us == first.state.mcu_time_us == 4000
    assert s.state is SessionState.RUNNING
    assert [(e.first, e.step_us) for e in rest] == [(False, 4000)] * 3
    assert [e.time_us for e in rest] == [8000, 12000, 16000] and s.time_us == 16000
    assert [e.seq for e in (first, *rest)] == [1, 2, 3, 4]  # the MCU's own frame numbers (its reply was 0)
    stats = s.stats
    assert (stats.frames_tx, stats.frames_rx, stats.ignored_frames, stats.stale_frames) == (2, 5, 0, 0)


def test_a_reply_of_another_major_fails_the_handshake_naming_both_versions() -> None:
    p = Pair(version=(2, 0))  # the simulator speaks 1.x: it answers with its version and stays unsynced
    (failed,) = p.exchange(p.session.hello())
    assert isinstance(failed, HandshakeFailed) and isinstance(failed.error, VersionMismatch)
    assert (failed.error.local, failed.error.remote) == ((2, 0), DEVICE_PROTOCOL_VERSION)
    assert "2.0" in str(failed.error) and "{}.{}".format(*DEVICE_PROTOCOL_VERSION) in str(failed.error)
    assert p.session.state is SessionState.FAILED and p.session.reply is None
    with pytest.raises(LocalProtocolError):
        p.session.configure(100, 100)


@pytest.mark.parametrize("type_byte", [0x19, 0x29])
def test_an_mcu_of_another_major_is_refused_whatever_its_type_byte(type_byte: int) -> None:
    # 0x29 is what a 2.x MCU sends: HELLO_REPLY keeps its layout across majors, so we can read why we refuse.
    s = HostSession()
    s.hello()
    (failed,) = s.receive(raw_frame(type_byte, 0, HelloReply(2, 3, (1, 0, 0), 12, 6).pack()))
    assert isinstance(failed, HandshakeFailed) and isinstance(failed.error, VersionMismatch)
    assert failed.error.remote == (2, 3) and s.state is SessionState.FAILED


def test_an_mcu_nak_version_mismatch_to_hello_fails_the_handshake_naming_our_version() -> None:
    s = HostSession()
    hello = s.hello()
    mcu_encoder = codec("binary")[1]
    (failed,) = s.receive(mcu_encoder.encode(Nak(0x11, 0, NakReason.VERSION_MISMATCH), 0))
    assert hello and isinstance(failed, HandshakeFailed) and isinstance(failed.error, VersionMismatch)
    assert failed.error.remote is None and "{}.{}".format(*PROTOCOL_VERSION) in str(failed.error)
    assert s.state is SessionState.FAILED


def test_an_mcu_with_another_number_of_drives_is_refused() -> None:
    p = Pair(channels=3)
    (failed,) = p.exchange(p.session.hello())
    assert isinstance(failed, HandshakeFailed) and isinstance(failed.error, ChannelMismatch)
    assert (failed.error.expected, failed.error.received) == (3, 6)
    assert "6 channels" in str(failed.error) and "3" in str(failed.error)
    assert p.session.state is SessionState.FAILED


@pytest.mark.parametrize("name", CODECS)
def test_a_refused_config_fails_the_handshake_naming_the_values_and_the_reason(name: str) -> None:
    p = Pair(name)
    p.exchange(p.session.hello())
    (failed,) = p.exchange(p.session.configure(1000, 1))  # watchdog shorter than two periods
    assert isinstance(failed, HandshakeFailed) and isinstance(failed.error, ConfigRefused)
    assert (failed.error.rate_hz, failed.error.watchdog_ms, failed.error.reason) == (1000, 1, NakReason.OUT_OF_RANGE)
    assert all(part in str(failed.error) for part in ("rate_hz=1000", "watchdog_ms=1", "OUT_OF_RANGE"))
    assert p.session.state is SessionState.FAILED
    assert p.session.receive(p.mcu_frame(p.mcu.state())) == []  # no STATE counts in FAILED
    # hello() leaves FAILED: a sane configuration then runs.
    p.start(rate_hz=1000, watchdog_ms=20)
    assert p.session.state is SessionState.RUNNING


def test_a_duplicate_reply_is_ignored() -> None:
    p = Pair()
    reply = p.to_mcu(p.session.hello())
    assert len(p.session.receive(reply)) == 1
    assert p.session.receive(reply) == [] and p.session.stats.ignored_frames == 1
    assert p.session.state is SessionState.SYNCED


def test_state_before_the_session_runs_is_ignored_and_counted() -> None:
    p = Pair()
    s = p.session
    stray = p.mcu_frame(p.mcu.state())
    assert s.receive(stray) == []  # IDLE
    reply = p.to_mcu(s.hello())
    assert s.receive(stray) == []  # AWAITING_REPLY: an old session's STATE still in flight
    s.receive(reply)
    assert s.receive(stray) == []  # SYNCED, CONFIG not sent yet
    assert s.stats.ignored_frames == 3 and s.time_us is None


def test_old_session_frames_before_the_new_reply_are_ignored() -> None:
    p = Pair()
    p.start()
    refused = p.to_mcu(p.session.send(Setpoint(ZERO)))  # NOT_ENABLED, still on its way
    in_flight = p.tick()
    hello = p.session.hello()
    events = p.session.receive(refused + in_flight + p.to_mcu(hello))
    assert [type(e) for e in events] == [Synced]
    assert p.session.stats.ignored_frames == 2 and p.session.stats.naks == 0


def test_host_to_mcu_frames_from_the_mcu_are_ignored_and_counted() -> None:
    p = Pair()
    p.start()
    assert p.session.receive(p.mcu_frame(Setpoint(ZERO)) + p.mcu_frame(Hello(1, 0))) == []
    assert p.session.stats.ignored_frames == 2


# --- sending -------------------------------------------------------------------------------------------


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


# --- the timeline --------------------------------------------------------------------------------------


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


# --- NAKs ----------------------------------------------------------------------------------------------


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


# --- prepare / commit ----------------------------------------------------------------------------------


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


# --- bytes -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", CODECS)
def test_garbage_between_frames_is_counted_and_skipped(name: str) -> None:
    p = Pair(name)
    p.start(rate_hz=1000, watchdog_ms=20)
    end = b"\x00" if name == "binary" else b"\n"
    rng = random.Random(7)
    stream = b""
    for _ in range(20):
        stream += bytes(rng.randrange(1, 256) for _ in range(rng.randrange(1, 40))) + end + p.tick()
    events = p.session.receive(stream)
    assert len(events) == 20 and all(isinstance(e, StateReceived) for e in events)
    stats = p.session.stats
    assert stats.decode_errors >= 15 and stats.dropped_bytes > 20 * 10
    assert stats.crc_errors + stats.framing_errors <= stats.decode_errors


@pytest.mark.parametrize("name", CODECS)
def test_byte_by_byte_feeding_gives_the_same_events(name: str) -> None:
    whole, split = Pair(name), Pair(name)
    streams = []
    for p in (whole, split):
        reply = p.to_mcu(p.session.hello())
        p.session.receive(reply)
        p.to_mcu(p.session.configure(1000, 20))
        streams.append(b"".join(p.tick() for _ in range(10)))
    assert streams[0] == streams[1]
    one = whole.session.receive(streams[0])
    many = [e for i in range(len(streams[1])) for e in split.session.receive(streams[1][i : i + 1])]
    assert one == many and len(one) == 10


# --- property: whatever the link does to the MCU's bytes ----------------------------------------------


@cache
def recorded_run() -> tuple[bytes, tuple[bytes, ...]]:
    """A real run across the u32 wrap: the host's HELLO, then every frame the MCU sent, one chunk per frame."""
    p = Pair()
    p.mcu.advance_ns((WRAP - 20_000) * 1000)
    hello = p.session.hello()
    chunks = [p.to_mcu(hello)]
    p.session.receive(chunks[0])
    p.to_mcu(p.session.configure(1000, 20))
    for i in range(40):
        chunks.append(p.tick())
        if i % 9 == 4:  # a NAK now and then: the drives are off, SETPOINT is refused
            chunks.append(p.to_mcu(p.session.send(Setpoint(ZERO))))
    return hello, tuple(chunks)


edits = st.lists(st.sampled_from(["keep", "keep", "keep", "drop", "dup", "corrupt", "swap"]), min_size=50, max_size=50)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(edits=edits, cuts=st.lists(st.integers(1, 60), min_size=1, max_size=20), data=st.data())
def test_whatever_the_link_does_time_only_moves_forward(
    edits: list[str], cuts: list[int], data: st.DataObject
) -> None:
    _, chunks = recorded_run()
    out: list[bytes] = []
    for chunk, edit in zip(chunks, edits, strict=False):
        if edit == "drop":
            continue
        if edit == "corrupt":
            i = data.draw(st.integers(0, len(chunk) - 1))
            chunk = chunk[:i] + bytes([chunk[i] ^ data.draw(st.integers(1, 255))]) + chunk[i + 1 :]
        out.append(chunk)
        if edit == "dup":
            out.append(chunk)
        if edit == "swap" and len(out) >= 2:
            out[-1], out[-2] = out[-2], out[-1]
    stream = b"".join(out)
    pieces, at = [], 0
    for n in itertools.cycle(cuts):
        if at >= len(stream):
            break
        pieces.append(stream[at : at + n])
        at += n

    s = HostSession()
    s.hello()  # the recorded reply answers a HELLO of seq 0, as this one is
    events: list[SessionEvent] = []
    for piece in pieces:
        got = s.receive(piece)
        events += got
        if any(isinstance(e, Synced) for e in got):
            s.configure(1000, 20)  # its bytes go nowhere: the recorded MCU was configured

    states = [e for e in events if isinstance(e, StateReceived)]
    times = [e.time_us for e in states]
    assert all(a < b for a, b in itertools.pairwise(times))
    assert all(0 < e.step_us < 1 << 31 for e in states[1:])
    assert all(e.time_us % WRAP == e.state.mcu_time_us for e in states)  # the true delta, never a guessed one
    stats = s.stats
    assert stats.frames_rx == len(events) + stats.stale_frames + stats.ignored_frames

    # The oracle: the same pieces through a plain decoder, and the rules of docs/protocol.md applied by hand.
    decoder = Decoder()
    synced, configured, last, stale, accepted = False, False, None, 0, []
    for piece in pieces:
        decoder.feed(piece)
        for frame in decoder:
            m = frame.message
            if isinstance(m, HelloReply):
                synced = True
            elif isinstance(m, State) and configured:
                if last is not None and not 0 < (m.mcu_time_us - last) % WRAP < 1 << 31:
                    stale += 1
                    continue
                last = m.mcu_time_us
                accepted.append(m.mcu_time_us)
        configured = synced  # the caller configures once receive() has returned Synced
    assert stats.stale_frames == stale
    assert [e.state.mcu_time_us for e in states] == accepted
    if edits[: len(chunks)].count("keep") == len(chunks):
        assert stale == 0 and len(states) == 40


@pytest.mark.parametrize("name", CODECS)
@settings(max_examples=50, deadline=None)
@given(junk=st.lists(st.binary(max_size=90), max_size=8))
def test_any_bytes_in_any_state_never_raise(name: str, junk: list[bytes]) -> None:
    p = Pair(name)
    sessions = [HostSession(name)]  # IDLE
    p.start()
    sessions.append(p.session)  # RUNNING
    for s in sessions:
        rx, events = s.stats.frames_rx, 0
        for data in junk:
            events += len(s.receive(data))
        stats = s.stats
        assert stats.frames_rx - rx == events + stats.stale_frames + stats.ignored_frames  # each frame once


def test_the_recorded_run_crosses_the_wrap() -> None:
    hello, chunks = recorded_run()
    frames = [f for c in chunks for f in decode("binary", c)]
    raws = [f.message.mcu_time_us for f in frames if isinstance(f.message, State)]
    assert raws[0] > WRAP - 20_000 and raws[-1] < 30_000 and len(raws) == 40
    assert sum(isinstance(f.message, Nak) for f in frames) == 4
    assert decode("binary", hello)[0].seq == 0
