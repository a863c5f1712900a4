"""The simulated STM32's firmware logic, with no I/O: handshake, configuration, enable, watchdog and faults.

`SimulatedMCU` is driven from outside: `handle(frame)` for each frame the host sent (returns the replies),
`step(dt)` to let simulated time pass, `state()` for one tick of its timer (returns the STATE it sends). The
I/O runners in `service.sim.runner` call these from one thread at the configured rate; tests can call them
directly with simulated time. `excuse_ns(ns)` is the runner's side of the bargain: time its own thread was not
running (it woke past a deadline) is no silence of the host's, and does not count against the watchdog.

Semantics (docs/protocol.md section 4 is the reference; this implements it):
  * Nothing is sent unprompted until HELLO. Every HELLO is answered with a HELLO reply carrying our versions and
    starts a new session: drives off, configuration and pending SETPOINT forgotten, STATE stops; a latched
    fault stays. Same major → SYNCED; another major → UNSYNCED (the host reads our version and refuses).
    Anything else before the handshake → NAK HELLO_REQUIRED.
  * CONFIG (1 ≤ rate_hz ≤ 1000, 10 ≤ watchdog_ms ≤ 10000, watchdog at least two periods; else NAK OUT_OF_RANGE
    and the old configuration stays) starts STATE at rate_hz.
  * ENABLE: NAK NOT_CONFIGURED before CONFIG, NAK FAULT_LATCHED while a fault is latched; otherwise the drives
    power up holding where they are and the watchdog starts counting. ENABLE while enabled changes nothing.
  * SETPOINT: NAK NOT_CONFIGURED before CONFIG, NOT_ENABLED while disabled, OUT_OF_RANGE if an angle is
    beyond ±95°; otherwise it feeds the watchdog at once and becomes the target at the next tick (a newer one
    received before that tick supersedes it), when its seq becomes `last_setpoint_seq`.
  * Watchdog: enabled and no valid SETPOINT for watchdog_ms → drives off, fault WATCHDOG latched.
  * DISABLE always works (after the handshake). CLEAR_FAULT clears the latch; the drives stay off.
Commands that succeed have no reply: their effect shows in the next STATE.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from protocol import (
    ClearFault,
    Config,
    Disable,
    Enable,
    FaultCode,
    Frame,
    Hello,
    HelloReply,
    Message,
    Nak,
    NakReason,
    Setpoint,
    State,
)
from service.calibration import Calibration
from service.sim.potentiometer import Potentiometers
from service.sim.servo import ServoBank, ServoParams

__all__ = ["DEVICE_PROTOCOL_VERSION", "FIRMWARE_VERSION", "MCUCounters", "SimulatedMCU"]

FIRMWARE_VERSION = (0, 1, 0)
# The protocol version the simulated MCU reports. 1.1 only added STATE's adc_stale bit, which a device whose ADC
# converts exactly once per tick never sets: it implements 1.0 and says so (docs/protocol.md section 5; the C
# firmware in firmware/, which averages several conversions per tick, reports 1.1).
DEVICE_PROTOCOL_VERSION = (1, 0)
CHANNELS = 6
RATE_RANGE_HZ = (1, 1000)
WATCHDOG_RANGE_MS = (10, 10000)
# The watchdog must span at least two tick periods (watchdog_ms * rate_hz >= 2000), or one late SETPOINT trips it.
MIN_WATCHDOG_PERIODS = 2
# STATE.mcu_time_us is a free-running 32-bit µs counter, as on the STM32's TIM2; it wraps after ~71 min.
_TIME_MASK_US = (1 << 32) - 1


@dataclass(frozen=True, slots=True)
class MCUCounters:
    """What the device has done since it was created (survives `reset`, which is a test-side view)."""

    frames_handled: int = 0
    setpoints_applied: int = 0
    naks: int = 0
    states: int = 0
    watchdog_trips: int = 0
    resets: int = 0


def _type_code(message: Message) -> int:
    return int(message.TYPE)


class SimulatedMCU:
    """The device model: the STM32's firmware state machine, its six servos and its ADC.

    Args:
        calibration: the pots' true offsets and gains (default: the shipped calibration).
        seed: seeds the ADC noise.
        initial_angles: (6,) rad, where the cranks rest at power-on (default 0).
        servo: servo characteristics.
        noise_counts: ADC noise, counts rms.
    """

    def __init__(
        self,
        calibration: Calibration | None = None,
        seed: int = 0,
        initial_angles: npt.ArrayLike | None = None,
        servo: ServoParams | None = None,
        noise_counts: float = 0.5,
    ) -> None:
        self.calibration = calibration or Calibration.default()
        self.servos = ServoBank(CHANNELS, servo, initial_angles)
        self.pots = Potentiometers(self.calibration, noise_counts, np.random.default_rng(seed))
        self._frames = 0
        self._setpoints = 0
        self._naks = 0
        self._states = 0
        self._trips = 0
        self._resets = 0
        self._clear_session()

    def _clear_session(self) -> None:
        """Power-on: what HELLO drops, and the fault latch and clock as well."""
        self._time_ns = 0
        self._watchdog_ns = 0
        self._fault = FaultCode.NONE
        self._last_feed_ns = 0
        self._drop_session()

    def _drop_session(self) -> None:
        """What HELLO does: drives off, no configuration, nothing pending; the fault latch and clock stay."""
        self._handshaken = False
        self._rate_hz: int | None = None
        self._enabled = False
        self._pending: tuple[npt.NDArray[np.float64], int] | None = None
        self._last_setpoint_seq = 0
        self.servos.power(False)

    # --- what the runner and tests read ---------------------------------------------------------------

    @property
    def handshaken(self) -> bool:
        return self._handshaken

    @property
    def rate_hz(self) -> int | None:
        """The STATE rate CONFIG set, or None before CONFIG (then the timer sends nothing)."""
        return self._rate_hz

    @property
    def enabled(self) -> bool:
        return self._enabled

    @property
    def fault(self) -> FaultCode:
        return self._fault

    @property
    def time_us(self) -> int:
        """The MCU's own µs clock since power-on or the last reset (not wrapped)."""
        return self._time_ns // 1000

    @property
    def angles(self) -> npt.NDArray[np.float64]:
        """(6,) rad, the drives' true angles (what the pots measure, before noise)."""
        return self.servos.angles

    @property
    def counters(self) -> MCUCounters:
        return MCUCounters(self._frames, self._setpoints, self._naks, self._states, self._trips, self._resets)

    # --- fault injection --------------------------------------------------------------------------------

    def reset(self) -> None:
        """Power-cycle the MCU: handshake, configuration, fault latch and clock are gone; drives go limp."""
        self._resets += 1
        self._clear_session()

    def stall(self, drive: int) -> None:
        """Jam drive `drive` (0-based): it stops following its setpoint. The firmware does not notice."""
        self._check_drive(drive)
        self.servos.stall(drive, True)

    def unstall(self, drive: int) -> None:
        self._check_drive(drive)
        self.servos.stall(drive, False)

    @staticmethod
    def _check_drive(drive: int) -> None:
        if not 0 <= drive < CHANNELS:
            raise ValueError(f"drive must be in 0..{CHANNELS - 1}, got {drive}")

    # --- time -------------------------------------------------------------------------------------------

    def step(self, dt: float) -> None:
        """Let `dt` seconds of simulated time pass: the servos move and the watchdog counts."""
        if dt < 0.0 or not math.isfinite(dt):
            raise ValueError(f"dt must be finite and >= 0, got {dt!r}")
        self.advance_ns(round(dt * 1e9))

    def advance_ns(self, ns: int) -> None:
        """`step` in integer nanoseconds, so a runner's clock and the MCU's never drift apart by rounding."""
        if ns < 0:
            raise ValueError(f"ns must be >= 0, got {ns}")
        if self._enabled:
            trip_at = self._last_feed_ns + self._watchdog_ns
            if self._time_ns + ns >= trip_at:
                # Move the drives exactly up to the moment the watchdog fires, then cut them off.
                before = max(0, trip_at - self._time_ns)
                self.servos.step(before * 1e-9)
                self._time_ns += before
                ns -= before
                self._trip_watchdog()
        self.servos.step(ns * 1e-9)
        self._time_ns += ns

    def excuse_ns(self, ns: int) -> None:
        """Let the next `ns` of MCU time not count against the host's watchdog.

        A runner's thread that wakes `ns` past its timer's deadline was itself not running: the STATEs it owed were
        not sent, so the host, which answers each STATE, had nothing to answer, and the SETPOINTs it did send are
        still unread. The real MCU's timer is never late, so none of that silence is the host's. The watchdog's
        last-feed mark moves forward by `ns`; a host that stays silent beyond that still trips it, after exactly
        `watchdog_ms` of time that counted. A no-op while disabled: ENABLE starts the count afresh anyway.

        Args:
            ns: nanoseconds of the coming MCU time to excuse.

        Raises:
            ValueError: `ns` is negative.
        """
        if ns < 0:
            raise ValueError(f"ns must be >= 0, got {ns}")
        if self._enabled:
            self._last_feed_ns += ns

    def _feed(self) -> None:
        # Never back: an excused interval that has not yet passed stays excused after a feed inside it.
        self._last_feed_ns = max(self._last_feed_ns, self._time_ns)

    def _trip_watchdog(self) -> None:
        self._enabled = False
        self._pending = None
        self._fault = FaultCode.WATCHDOG
        self._trips += 1
        self.servos.power(False)

    # --- messages ---------------------------------------------------------------------------------------

    def state(self) -> State:
        """One tick of the MCU's timer: sample the pots, apply the newest SETPOINT, return the STATE to send."""
        self._states += 1
        a = self.pots.read(self.servos.angles)
        if self._pending is not None:
            targets, self._last_setpoint_seq = self._pending
            self._pending = None
            self.servos.set_targets(targets)
        return State(
            mcu_time_us=self.time_us & _TIME_MASK_US,
            last_setpoint_seq=self._last_setpoint_seq,
            adc=(a[0], a[1], a[2], a[3], a[4], a[5]),
            enabled=self._enabled,
            watchdog_tripped=self._fault == FaultCode.WATCHDOG,
            fault=self._fault,
        )

    def handle(self, frame: Frame) -> list[Message]:
        """Apply one frame from the host; return the replies to send (HELLO reply or NAK, else nothing)."""
        self._frames += 1
        replies = self._dispatch(frame)
        self._naks += sum(isinstance(r, Nak) for r in replies)
        return replies

    def _dispatch(self, frame: Frame) -> list[Message]:
        message = frame.message
        if isinstance(message, Hello):
            self._drop_session()
            # Another major gets our version too (the layout is frozen), so its host can say why it refuses.
            self._handshaken = message.major == DEVICE_PROTOCOL_VERSION[0]
            major, minor = DEVICE_PROTOCOL_VERSION
            return [HelloReply(major, minor, FIRMWARE_VERSION, self.calibration.adc_bits, CHANNELS)]
        if not isinstance(message, Config | Enable | Disable | Setpoint | ClearFault):
            # An MCU→host message sent to the MCU: a type this end does not accept.
            return [self._nak(frame, NakReason.UNKNOWN_TYPE)]
        if not self._handshaken:
            return [self._nak(frame, NakReason.HELLO_REQUIRED)]
        if isinstance(message, Config):
            return self._config(frame, message)
        if isinstance(message, Enable):
            return self._enable(frame)
        if isinstance(message, Disable):
            self._enabled = False
            self._pending = None
            self.servos.power(False)
            return []
        if isinstance(message, Setpoint):
            return self._setpoint(frame, message.angles)
        self._fault = FaultCode.NONE  # ClearFault
        return []

    def _config(self, frame: Frame, message: Config) -> list[Message]:
        if not RATE_RANGE_HZ[0] <= message.rate_hz <= RATE_RANGE_HZ[1]:
            return [self._nak(frame, NakReason.OUT_OF_RANGE)]
        if not WATCHDOG_RANGE_MS[0] <= message.watchdog_ms <= WATCHDOG_RANGE_MS[1]:
            return [self._nak(frame, NakReason.OUT_OF_RANGE)]
        if message.watchdog_ms * message.rate_hz < MIN_WATCHDOG_PERIODS * 1000:
            return [self._nak(frame, NakReason.OUT_OF_RANGE)]
        self._rate_hz = int(message.rate_hz)
        self._watchdog_ns = int(message.watchdog_ms) * 1_000_000
        self._feed()  # a new timeout restarts the count
        return []

    def _enable(self, frame: Frame) -> list[Message]:
        if self._rate_hz is None:
            return [self._nak(frame, NakReason.NOT_CONFIGURED)]
        if self._fault != FaultCode.NONE:
            return [self._nak(frame, NakReason.FAULT_LATCHED)]
        if not self._enabled:
            self._enabled = True
            self.servos.power(True)
            self._last_feed_ns = self._time_ns
        return []

    def _setpoint(self, frame: Frame, angles: Sequence[float]) -> list[Message]:
        if self._rate_hz is None:
            return [self._nak(frame, NakReason.NOT_CONFIGURED)]
        if not self._enabled:
            return [self._nak(frame, NakReason.NOT_ENABLED)]
        limit = self.servos.params.limit
        # A hair of slack: the wire quantises angles, and ±95° exactly must stay legal after the round trip.
        if len(angles) != CHANNELS or any(not abs(a) <= limit + 1e-9 for a in angles):
            return [self._nak(frame, NakReason.OUT_OF_RANGE)]
        self._pending = (np.asarray(angles, dtype=np.float64), frame.seq)
        self._feed()
        self._setpoints += 1
        return []

    def _nak(self, frame: Frame, reason: NakReason) -> Nak:
        return Nak(refused_type=_type_code(frame.message), refused_seq=frame.seq, reason=reason)
