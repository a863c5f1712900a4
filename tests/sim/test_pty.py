"""The simulator over a real pty, driven by the real protocol codec through pyserial.

The late-wake rule (a device thread that woke late does not blame the host) is tested here at both levels: the
device model's `excuse_ns` in simulated time, then the runner applying it over a real pty.
"""

from __future__ import annotations

import math
import struct
import time
from binascii import crc_hqx
from collections.abc import Iterator

import numpy as np
import pytest

from protocol import (
    CRC_INIT,
    ClearFault,
    Config,
    Disable,
    Enable,
    FaultCode,
    Frame,
    Hello,
    HelloReply,
    Message,
    NakReason,
    Setpoint,
    State,
    VersionMismatch,
    check_hello_reply,
    cobs_encode,
)
from service.calibration import Calibration
from service.sim import PtySimulator, SimulatedMCU, SimulatorStateError, TcpSimulator
from tests.sim.host import WAIT_S, Host

CAL = Calibration.default()
TARGET = tuple(math.radians(d) for d in (25.0, -40.0, 60.0, -15.0, 80.0, -70.0))


@pytest.fixture
def sim() -> Iterator[PtySimulator]:
    with PtySimulator(seed=11) as simulator:
        yield simulator


@pytest.fixture
def host(sim: PtySimulator) -> Iterator[Host]:
    with Host(sim.port) as h:
        yield h


def settle(host: Host, angles: tuple[float, ...], states: int = 100) -> list[State]:
    """Stream SETPOINTs until the drives had time to arrive (~0.5 s of MCU time at 200 Hz)."""
    return host.follow(angles, states)


def assert_at(states: list[State], angles: tuple[float, ...], counts: float = 2.0) -> None:
    adc = np.array([s.adc for s in states], dtype=float)
    expected = CAL.counts_from_angles(np.array(angles))
    assert np.all(np.abs(adc - expected) <= counts + 1), (adc.mean(axis=0), expected)
    assert np.all(np.abs(adc.mean(axis=0) - expected) <= 1.0)
    # And through the calibration, as the daemon reads it: within two counts' worth of angle.
    measured = CAL.angles_from_counts(adc.mean(axis=0))
    assert np.all(np.abs(measured - np.array(angles)) <= counts / np.abs(CAL.gain))


def test_port_is_only_known_after_start() -> None:
    sim = PtySimulator()
    with pytest.raises(SimulatorStateError):
        _ = sim.port
    sim.stop()  # stopping a simulator that never ran is harmless


def test_nothing_is_sent_before_hello(sim: PtySimulator, host: Host) -> None:
    # The device is silent until spoken to: the first thing the host ever receives is the HELLO reply.
    reply = host.hello()
    assert reply == HelloReply(1, 0, (0, 1, 0), 12, 6)
    assert len(host.received) == 1


def test_setpoint_stream_converges_to_the_targets(sim: PtySimulator, host: Host) -> None:
    host.start(rate_hz=200, watchdog_ms=500)
    settle(host, TARGET, 120)
    tail = host.follow(TARGET, 20)
    assert_at(tail, TARGET)
    assert all(s.enabled and s.fault == FaultCode.NONE for s in tail)
    # STATE answers the newest SETPOINT, which is one the host sent.
    assert 0 < tail[-1].last_setpoint_seq <= host.seq
    # The MCU stamps STATE with its own timer: consecutive stamps are whole 5 ms periods apart.
    stamps = np.array([s.mcu_time_us for s in tail])
    gaps = np.diff(stamps)
    assert np.all(gaps > 0)
    assert np.all(np.abs(gaps / 5000 - np.round(gaps / 5000)) * 5000 <= 1)
    stats = sim.stats()
    assert stats.setpoints_applied >= 130
    assert stats.decoder.crc_errors == 0 and stats.naks_sent == 0


def test_stamps_stay_whole_periods_when_the_sim_thread_is_held_up_while_reading(
    sim: PtySimulator, host: Host, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A loaded host can deschedule the simulator's thread between its timer and its read for several periods.
    # The overdue STATEs must still carry their own ticks' stamps, never the (later) time the bytes were read.
    host.start(rate_hz=200, watchdog_ms=500)
    read = sim._on_readable
    held = {"count": 0}

    def slow_read(fd: int) -> bytes:
        data = read(fd)
        if data and held["count"] < 5:
            held["count"] += 1
            time.sleep(0.012)  # over two 5 ms periods
        return data

    monkeypatch.setattr(sim, "_on_readable", slow_read)
    stamps = np.array([s.mcu_time_us for s in host.follow(TARGET, 40)])
    assert held["count"] == 5
    gaps = np.diff(stamps)
    assert np.all(gaps > 0), gaps
    assert np.all(np.abs(gaps / 5000 - np.round(gaps / 5000)) * 5000 <= 1), gaps


def test_watchdog_trips_when_the_host_goes_silent_and_clear_fault_recovers(sim: PtySimulator, host: Host) -> None:
    host.start(rate_hz=200, watchdog_ms=60)
    fed = host.follow(TARGET, 10)[-1]
    tripped = host.next_state(lambda s: s.watchdog_tripped, "STATE with the watchdog tripped")
    assert not tripped.enabled and tripped.fault == FaultCode.WATCHDOG
    # It did not fire early: the last SETPOINT was answered to the STATE stamped `fed`.
    assert tripped.mcu_time_us - fed.mcu_time_us >= 60_000 - 5_000
    # STATE keeps flowing with the latch held.
    later = host.next_state()
    assert later.watchdog_tripped
    assert host.nak_for(host.send(Enable())).reason == NakReason.FAULT_LATCHED
    assert host.nak_for(host.send(Setpoint(TARGET))).reason == NakReason.NOT_ENABLED  # type: ignore[arg-type]
    host.send(ClearFault())
    cleared = host.next_state(lambda s: not s.watchdog_tripped, "STATE after CLEAR_FAULT")
    assert cleared.fault == FaultCode.NONE and not cleared.enabled
    host.send(Enable())
    host.next_state(lambda s: s.enabled, "STATE enabled again")
    settle(host, TARGET, 100)
    assert_at(host.follow(TARGET, 10), TARGET)
    assert sim.stats().mcu.watchdog_trips == 1


def enabled_mcu(watchdog_ms: int) -> SimulatedMCU:
    """A device model, handshaken, configured (200 Hz) and enabled at t = 0, in simulated time."""
    mcu = SimulatedMCU()
    messages: tuple[Message, ...] = (Hello(1, 0), Config(200, watchdog_ms), Enable())
    for seq, message in enumerate(messages, start=1):
        mcu.handle(Frame(seq, message))
    assert mcu.enabled
    return mcu


def test_the_runner_s_own_lateness_is_excused_and_only_that() -> None:
    mcu = enabled_mcu(watchdog_ms=50)
    mcu.handle(Frame(4, Setpoint(TARGET)))  # type: ignore[arg-type]
    mcu.step(0.030)
    mcu.excuse_ns(100_000_000)  # the device thread then woke 100 ms late: not the host's silence
    mcu.step(0.100)
    mcu.step(0.019)
    assert mcu.enabled and mcu.fault == FaultCode.NONE, "49 ms of counted silence is inside the 50 ms watchdog"
    mcu.step(0.002)
    assert not mcu.enabled and mcu.fault == FaultCode.WATCHDOG, "real silence past the excuse still trips"
    assert mcu.counters.watchdog_trips == 1


def test_a_feed_inside_an_excused_interval_does_not_shorten_it() -> None:
    mcu = enabled_mcu(watchdog_ms=50)
    mcu.excuse_ns(100_000_000)
    mcu.handle(Frame(4, Setpoint(TARGET)))  # type: ignore[arg-type]  # read before the late ticks passed
    mcu.step(0.149)
    assert mcu.enabled
    mcu.step(0.002)
    assert mcu.fault == FaultCode.WATCHDOG


def test_an_excuse_while_disabled_does_not_carry_into_enable() -> None:
    mcu = enabled_mcu(watchdog_ms=50)
    mcu.handle(Frame(4, Disable()))
    mcu.excuse_ns(1_000_000_000)
    mcu.handle(Frame(5, Enable()))
    mcu.step(0.051)
    assert mcu.fault == FaultCode.WATCHDOG
    with pytest.raises(ValueError):
        mcu.excuse_ns(-1)


def hold_up_once(sim: PtySimulator, monkeypatch: pytest.MonkeyPatch, seconds: float) -> dict[str, int]:
    """Deschedule the device thread once, for `seconds`, right after it reads the host's next bytes (as a busy
    machine would); the returned counter says whether that happened."""
    read = sim._on_readable
    held = {"count": 0}

    def descheduled_read(fd: int) -> bytes:
        data = read(fd)
        if data and held["count"] == 0:
            held["count"] += 1
            time.sleep(seconds)
        return data

    monkeypatch.setattr(sim, "_on_readable", descheduled_read)
    return held


def test_a_device_thread_held_up_past_the_watchdog_does_not_blame_the_host(
    sim: PtySimulator, host: Host, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A busy machine deschedules the device thread for twice the watchdog. The host answered every STATE it got;
    # it got none meanwhile, and the SETPOINT it sent last is what the thread was reading.
    host.start(rate_hz=200, watchdog_ms=100)
    host.follow(TARGET, 10)
    held = hold_up_once(sim, monkeypatch, 0.2)
    states = host.follow(TARGET, 60)
    assert held["count"] == 1
    assert all(s.enabled and not s.watchdog_tripped for s in states), [s.fault for s in states]
    stats = sim.stats()
    assert stats.mcu.watchdog_trips == 0
    assert stats.late_wakes >= 1
    # The overdue ticks were still sent, stamped on their own periods: the MCU's clock did not stop.
    stamps = np.array([s.mcu_time_us for s in states])
    assert stamps[-1] - stamps[0] >= 200_000


def test_a_host_that_stops_answering_still_trips_a_late_device(
    sim: PtySimulator, host: Host, monkeypatch: pytest.MonkeyPatch
) -> None:
    host.start(rate_hz=200, watchdog_ms=100)
    host.follow(TARGET, 10)
    held = hold_up_once(sim, monkeypatch, 0.2)
    last = host.next_state()
    host.send(Setpoint(TARGET))  # type: ignore[arg-type]  # the last one: the host then really falls silent
    tripped = host.next_state(lambda s: s.watchdog_tripped, "STATE with the watchdog tripped")
    assert held["count"] == 1 and sim.stats().late_wakes >= 1
    assert tripped.fault == FaultCode.WATCHDOG and not tripped.enabled
    assert sim.stats().mcu.watchdog_trips == 1
    # Not early: the full watchdog of counted time after the last feed, which came within a period of `last`.
    assert tripped.mcu_time_us - last.mcu_time_us >= 100_000


def test_version_mismatch_is_refused_by_the_host_naming_both_versions(sim: PtySimulator, host: Host) -> None:
    host.send(Hello(2, 0))
    reply = host.wait_for(lambda m: isinstance(m, HelloReply), "HELLO reply to a v2 HELLO").message
    assert isinstance(reply, HelloReply)
    with pytest.raises(VersionMismatch, match=r"2\.0.*1\.0"):
        check_hello_reply(reply, local=(2, 0))
    # A peer of another major frames its HELLO with its own major in the type byte; still told our version.
    raw = struct.pack("<BHBB", 0x21, 77, 2, 0)
    host.send_raw(cobs_encode(raw + struct.pack("<H", crc_hqx(raw, CRC_INIT))) + b"\x00")
    frame = host.wait_for(lambda m: isinstance(m, HelloReply), "HELLO reply to a 0x21 HELLO")
    assert frame.message == HelloReply(1, 0, (0, 1, 0), 12, 6)
    # And the session is still closed.
    assert host.nak_for(host.send(Config(100, 100))).reason == NakReason.HELLO_REQUIRED
    # Any other frame of another major is refused as such.
    raw = struct.pack("<BH", 0x22, 78) + bytes(4)
    host.send_raw(cobs_encode(raw + struct.pack("<H", crc_hqx(raw, CRC_INIT))) + b"\x00")
    nak = host.nak_for(78)
    assert nak.reason == NakReason.VERSION_MISMATCH and nak.refused_type == 0x22


def test_corrupted_bytes_cost_at_most_the_frame_they_hit(sim: PtySimulator, host: Host) -> None:
    host.start(rate_hz=200, watchdog_ms=1000, enable=False)
    seqs: list[int] = []
    hits = 5
    for _ in range(hits):
        for _ in range(10):
            host.next_state()
        sim.faults.corrupt_next_frame("tx")
    for _ in range(20):
        host.next_state()
    seqs = [f.seq for f in host.received if isinstance(f.message, State)]
    sent = set(range(seqs[0], seqs[-1] + 1))
    lost = sent - set(seqs)
    assert len(lost) == hits, sorted(lost)
    # Each lost frame is one CRC (or COBS) error on the host, and every other frame arrived intact.
    assert host.decoder.stats.crc_errors + host.decoder.stats.framing_errors == hits
    assert sim.stats().tx_line.bytes_corrupted == hits


def test_a_corrupted_setpoint_is_dropped_and_the_next_one_applies(sim: PtySimulator, host: Host) -> None:
    host.start(rate_hz=200, watchdog_ms=1000)
    host.follow(TARGET, 5)
    sim.faults.corrupt_next_frame("rx")
    bad = host.send(Setpoint(TARGET))  # type: ignore[arg-type]
    good = host.send(Setpoint(TARGET))  # type: ignore[arg-type]
    state = host.next_state(lambda s: s.last_setpoint_seq == good, "STATE acknowledging the next SETPOINT")
    assert state.last_setpoint_seq != bad
    stats = sim.stats()
    assert stats.decoder.crc_errors + stats.decoder.framing_errors == 1
    assert stats.naks_sent == 0  # a damaged frame is not NAKed: its seq cannot be trusted


def test_random_line_noise_is_bounded_loss(sim: PtySimulator, host: Host) -> None:
    host.start(rate_hz=500, watchdog_ms=1000, enable=False)
    sim.faults.corrupt_rate = 0.002
    for _ in range(600):
        host.next_state()
    sim.faults.corrupt_rate = 0.0
    seqs = [f.seq for f in host.received if isinstance(f.message, State)]
    lost = (seqs[-1] - seqs[0] + 1) - len(seqs)
    corrupted = sim.stats().tx_line.bytes_corrupted
    assert corrupted > 0
    # A hit delimiter joins two frames, so one byte can cost two; never more.
    assert lost <= 2 * corrupted


def test_reset_requires_hello_again(sim: PtySimulator, host: Host) -> None:
    host.start(rate_hz=200, watchdog_ms=500)
    before = host.follow(TARGET, 5)[-1]
    sim.faults.reset()
    assert host.nak_for(host.send(Config(200, 500))).reason == NakReason.HELLO_REQUIRED
    assert host.hello() == HelloReply(1, 0, (0, 1, 0), 12, 6)
    host.send(Config(200, 500))
    after = host.next_state(lambda s: s.mcu_time_us < before.mcu_time_us, "STATE from the restarted clock")
    assert not after.enabled and after.last_setpoint_seq == 0
    assert host.nak_for(host.send(Setpoint(TARGET))).reason == NakReason.NOT_ENABLED  # type: ignore[arg-type]


def test_a_stalled_drive_stops_following(sim: PtySimulator, host: Host) -> None:
    host.start(rate_hz=200, watchdog_ms=500)
    home = (0.0,) * 6
    settle(host, home, 20)
    sim.faults.stall(2)
    settle(host, TARGET, 120)
    tail = host.follow(TARGET, 10)
    stuck = (TARGET[0], TARGET[1], 0.0, *TARGET[3:])
    assert_at(tail, stuck)
    assert all(s.fault == FaultCode.NONE for s in tail)  # the firmware cannot tell; the host must
    sim.faults.unstall(2)
    settle(host, TARGET, 100)
    assert_at(host.follow(TARGET, 10), TARGET)


def test_disabled_drives_hold_their_angles(sim: PtySimulator, host: Host) -> None:
    host.start(rate_hz=200, watchdog_ms=100)
    settle(host, TARGET, 120)
    host.send(Disable())
    host.next_state(lambda s: not s.enabled, "STATE disabled")
    seq = host.send(Setpoint((0.0,) * 6))
    assert host.nak_for(seq).reason == NakReason.NOT_ENABLED
    held = [host.next_state() for _ in range(60)]  # 300 ms: longer than the watchdog, which must stay quiet
    assert_at(held, TARGET)
    assert not any(s.enabled or s.watchdog_tripped for s in held)


def test_silent_device_keeps_running(sim: PtySimulator, host: Host) -> None:
    host.start(rate_hz=200, watchdog_ms=1000)
    sim.faults.silent = True
    sent = sim.stats().states_sent
    host.send(Disable())  # still obeyed while it says nothing
    deadline = time.monotonic() + WAIT_S
    while sim.stats().mcu.states < sim.stats().mcu.states + 0 and time.monotonic() < deadline:
        pass
    start_states = sim.stats().mcu.states
    while sim.stats().mcu.states < start_states + 20:
        assert time.monotonic() < deadline, "the device timer stopped while silent"
        time.sleep(0.01)
    assert sim.stats().states_sent <= sent + 1  # at most one already on its way
    sim.faults.silent = False
    state = host.next_state(lambda s: not s.enabled, "STATE after silence")
    assert not state.enabled


def test_fixed_rate_override_and_stop_joins(sim: PtySimulator) -> None:
    with PtySimulator(rate_hz=50, seed=2) as fixed, Host(fixed.port) as h:
        h.start(rate_hz=1000, watchdog_ms=1000, enable=False)
        stamps = [h.next_state().mcu_time_us for _ in range(5)]
        gaps = np.diff(stamps)
        # The device timer runs at 50 Hz (20 ms), not at the 1 kHz CONFIG asked for.
        assert np.all(gaps >= 20_000 - 1)
    assert not fixed.running


def test_text_mode_over_a_pty_converges_and_a_corrupted_byte_costs_one_line() -> None:
    with PtySimulator(codec="text", seed=4) as text_sim, Host(text_sim.port, "text") as h:
        h.start(rate_hz=100, watchdog_ms=500)
        settle(h, TARGET, 60)
        assert_at(h.follow(TARGET, 10), TARGET)
        before = [f.seq for f in h.received if isinstance(f.message, State)]
        text_sim.faults.corrupt_next_frame("tx")
        for _ in range(10):
            h.next_state()
        seqs = [f.seq for f in h.received if isinstance(f.message, State)][len(before) - 1 :]
        assert (seqs[-1] - seqs[0] + 1) - len(seqs) == 1  # exactly the line that was hit
        assert h.decoder.stats.errors == 1
        assert text_sim.stats().decoder.errors == 0


def test_tcp_simulator_speaks_the_same_protocol() -> None:
    with TcpSimulator(seed=5) as tcp_sim, Host(tcp_sim.url) as h:
        assert h.hello() == HelloReply(1, 0, (0, 1, 0), 12, 6)
        h.start(rate_hz=200, watchdog_ms=500)
        settle(h, TARGET, 100)
        assert_at(h.follow(TARGET, 10), TARGET)
        assert tcp_sim.stats().connections == 1
