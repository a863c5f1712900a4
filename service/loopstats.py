"""Control-loop statistics over a sliding window: achieved rate, period jitter, compute time, response latency.

Recording is a few array stores per tick; the percentiles are computed at most every `summary_interval` seconds,
because a p99 over a thousand samples each tick would cost more than the tick itself.
"""

from __future__ import annotations

import numpy as np

from service.model import LoopStats

__all__ = ["LoopRecorder"]


class _Ring:
    def __init__(self, size: int) -> None:
        self.data = np.zeros(size)
        self.n = 0

    def add(self, value: float) -> None:
        self.data[self.n % self.data.size] = value
        self.n += 1

    def values(self) -> np.ndarray:
        return self.data[: min(self.n, self.data.size)]

    def clear(self) -> None:
        self.n = 0


def _pct(values: np.ndarray) -> tuple[float, float, float]:
    if values.size == 0:
        return 0.0, 0.0, 0.0
    p50, p99 = np.percentile(values, [50.0, 99.0])
    return float(p50), float(p99), float(values.max())


# Ticks the sliding-window statistics cover (2 s at 1 kHz).
WINDOW_TICKS = 2000


class LoopRecorder:
    """Per-tick timing, summarised into `LoopStats`.

    Jitter is measured on the MCU's timestamps against the nominal period (that is the sampling clock), and on the
    host's arrival times as well: the host figure is what USB and the event loop add on top.
    """

    def __init__(self, target_rate: float, window: int = WINDOW_TICKS, summary_interval: float = 0.5) -> None:
        self.target_rate = target_rate
        self.period = 1.0 / target_rate
        self.summary_interval = summary_interval
        self._arrival_jitter = _Ring(window)
        self._compute = _Ring(window)
        self._latency = _Ring(window)
        self._mcu_times = _Ring(window)
        self.ticks = 0
        self.overruns = 0
        self.missed = 0
        self.host_stalls = 0
        self._last_rx: float | None = None
        self._last_mcu: float | None = None
        self._last_summary = -1e9
        self._stats = LoopStats(target_rate=target_rate)

    def reset_link(self) -> None:
        """A new connection: the gap since the old one is neither jitter nor missed ticks."""
        self._last_rx = None
        self._last_mcu = None

    def tick(self, t_rx: float, mcu_time: float, *, arrival: bool = True) -> None:
        """One STATE. `arrival` False: it was read in a batch (`service.core.pacing`), so its arrival time is
        the batch's and says nothing of the link's jitter."""
        self.ticks += 1
        if arrival and self._last_rx is not None:
            self._arrival_jitter.add(abs((t_rx - self._last_rx) - self.period))
        if self._last_mcu is not None:
            gap = mcu_time - self._last_mcu
            lost = round(gap / self.period) - 1
            if lost > 0:
                self.missed += lost
        self._last_rx = t_rx if arrival else None
        self._last_mcu = mcu_time
        self._mcu_times.add(mcu_time)

    def host_stall(self) -> None:
        """The host itself stalled (a timer woke far too late): counted, not a fault."""
        self.host_stalls += 1
        self._last_summary = -1e9  # show it at the next read

    def response(self, latency: float) -> None:
        self._latency.add(latency)

    def computed(self, seconds: float) -> None:
        self._compute.add(seconds)
        if seconds > self.period:
            self.overruns += 1

    def stats(self, now: float) -> LoopStats:
        if now - self._last_summary < self.summary_interval:
            return self._stats
        self._last_summary = now
        mcu = self._mcu_times.values()
        rate = 0.0
        if mcu.size >= 2:
            span = float(mcu.max() - mcu.min())
            rate = (mcu.size - 1) / span if span > 0 else 0.0
        j50, j99, jmax = _pct(self._arrival_jitter.values())
        c50, c99, cmax = _pct(self._compute.values())
        l50, l99, lmax = _pct(self._latency.values())
        self._stats = LoopStats(
            target_rate=self.target_rate,
            rate=rate,
            ticks=self.ticks,
            overruns=self.overruns,
            jitter_p50=j50,
            jitter_p99=j99,
            jitter_max=jmax,
            compute_p50=c50,
            compute_p99=c99,
            compute_max=cmax,
            missed=self.missed,
            latency_p50=l50,
            latency_p99=l99,
            latency_max=lmax,
            host_stalls=self.host_stalls,
        )
        return self._stats
