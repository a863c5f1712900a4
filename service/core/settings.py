"""What the control core needs from the configuration, in SI units."""

from __future__ import annotations

import math
from dataclasses import dataclass

from service.core.pacing import batch_ticks

__all__ = ["ControllerSettings"]


@dataclass(frozen=True, slots=True)
class ControllerSettings:
    """The control core's settings (SI: seconds, radians).

    `servo_time_constant` is the drives' first-order position response: the tracking-error check allows for the
    lag it implies (`service.core.safety`). `state_rate_hz` is how often the measured state is made (forward
    kinematics, the snapshot, its listeners): at most that rate, on every n-th tick; 0 or anything at or above
    `rate_hz`, every tick. `idle_read` is how long the core may leave STATEs unread while nothing moves
    (`service.core.pacing`; 0: every STATE as it comes). `stale_periods` × the period, but at least `stale_min`,
    is the longest gap in the STATE frames that is not the MCU going silent.
    """

    robot: str = "default"
    rate_hz: int = 500
    watchdog_ms: int = 100
    tracking_error: float = math.radians(10.0)
    tracking_error_time: float = 0.25
    servo_time_constant: float = 0.020
    state_rate_hz: float = 100.0
    idle_read: float = 0.010
    stale_periods: float = 3.0
    stale_min: float = 0.05
    handshake_timeout: float = 1.0
    reconnect_min: float = 0.2
    reconnect_max: float = 5.0
    baud: int = 1_000_000
    codec: str = "binary"
    event_loop: str = "uvloop"  # the core's own thread's loop: "uvloop" or "asyncio" (service.core.runner)

    @property
    def state_every(self) -> int:
        """Ticks per measured state (1: every tick)."""
        if self.state_rate_hz <= 0 or self.state_rate_hz >= self.rate_hz:
            return 1
        # At most once every 10^6 ticks (17 min at 1 kHz): a rate near zero must not overflow the tick count.
        return math.ceil(min(self.rate_hz / self.state_rate_hz, 1e6) - 1e-9)

    @property
    def batch_ticks(self) -> int:
        """STATE periods per read while nothing moves (1: every STATE as it comes)."""
        period = 1.0 / self.rate_hz
        return batch_ticks(self.idle_read, period, self.state_every, self.watchdog_ms / 1000.0, self.stale_bound)

    @property
    def stale_bound(self) -> float:
        """s, the longest gap in the STATE frames that is not the MCU going silent."""
        # A host without real-time scheduling cannot promise 3 periods (6 ms at 500 Hz): GC pauses and GIL
        # hand-offs alone exceed that. The floor keeps a slow host from faulting a live MCU.
        return max(self.stale_periods / self.rate_hz, self.stale_min)
