"""Prometheus metrics for the daemon, served as `GET /metrics`.

Every `Metrics` owns its own `CollectorRegistry`, never prometheus-client's global one, so two daemons (or two
tests) in one process do not collide on metric names.

Most numbers arrive as cumulative totals in each `StateSnapshot` (frames received, CRC errors, overruns).
Prometheus counters must never go backwards, but those totals can restart from zero (a new link object after a
reconnect, a restarted loop window), so `observe_snapshot` adds the increase since the last snapshot and, when
a total drops, treats the new value as counted from zero. Values are in base units (seconds, radians, metres),
as Prometheus convention wants, even though REST and the config speak millimetres and degrees.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    generate_latest,
)

from service.model import Event, EventKind, Mode, StateSnapshot

__all__ = ["LATENCY_BUCKETS", "Metrics"]

# STATE received -> SETPOINT written: a healthy tick is ~100 µs and a 500 Hz loop has 2 ms, so resolve
# 50 µs..10 ms finely and keep a few coarse buckets above to see how bad the outliers are.
LATENCY_BUCKETS: tuple[float, ...] = (
    25e-6, 50e-6, 75e-6, 100e-6, 150e-6, 200e-6, 300e-6, 400e-6, 500e-6, 750e-6,
    1e-3, 1.5e-3, 2e-3, 3e-3, 5e-3, 7.5e-3, 10e-3, 20e-3, 50e-3, 100e-3,
)  # fmt: skip
# Newton FK warm-started from the previous pose converges in 2-4 iterations; the tail shows trouble.
FK_ITERATION_BUCKETS: tuple[float, ...] = (1, 2, 3, 4, 5, 6, 8, 10, 15, 20, 30, 50)


class _Total:
    """Feeds a counter from a cumulative total that may restart from zero."""

    __slots__ = ("_counter", "_last")

    def __init__(self, counter: Counter) -> None:
        self._counter = counter
        self._last: int | None = None

    def update(self, total: int) -> None:
        if self._last is None:
            increase = total
        elif total >= self._last:
            increase = total - self._last
        else:
            increase = total  # the source restarted: everything it has now is new
        self._last = total
        if increase > 0:
            self._counter.inc(increase)


class Metrics:
    """The daemon's metrics, in a registry of their own.

    Feed it from the controller: `observe_snapshot` from an `on_state` listener (or, cheaper for the loop,
    `observe_tick` there and a `source` that `render` reads the latest snapshot from), `observe_event` (or
    `count_fault`) from an `on_event` listener, `observe_response_latency` from the control loop after each
    SETPOINT is written. Safe to call from the control loop's thread while the HTTP server renders.

    Reconnects may be reported both ways, by `count_reconnect()` from the link and as `LinkStats.reconnects`
    in snapshots; the counter follows the larger of the two, so either alone is complete and both together
    do not count a reconnect twice.

    Args:
        robot: the configured robot name, exported as a label of `hexapod_info`.
        version: the daemon's version, likewise.
        source: the latest snapshot (`Controller.snapshot`), observed at every `render`.
    """

    def __init__(
        self, robot: str = "default", version: str = "", source: Callable[[], StateSnapshot] | None = None
    ) -> None:
        self._source = source
        self.registry = CollectorRegistry(auto_describe=True)
        r = self.registry
        self._lock = threading.Lock()

        info = Gauge(
            "hexapod_info",
            "Constant 1; labels say which robot and daemon version",
            ["robot", "version"],
            registry=r,
        )
        info.labels(robot=robot, version=version).set(1)

        self.mode = Gauge(
            "hexapod_mode", "1 for the controller's current mode, 0 for the others", ["mode"], registry=r
        )
        for mode in Mode:
            self.mode.labels(mode=mode.value).set(0)

        self.loop_rate = Gauge("hexapod_loop_rate_hz", "Measured control-loop tick rate", registry=r)
        self.loop_target_rate = Gauge(
            "hexapod_loop_target_rate_hz", "Configured control-loop rate", registry=r
        )
        self.loop_jitter_p99 = Gauge(
            "hexapod_loop_jitter_p99_seconds",
            "99th percentile tick start jitter over the recent window",
            registry=r,
        )
        self.loop_compute_p99 = Gauge(
            "hexapod_loop_compute_p99_seconds",
            "99th percentile tick compute time over the recent window",
            registry=r,
        )
        self.loop_ticks = Counter("hexapod_loop_ticks", "Control-loop ticks", registry=r)
        self.loop_overruns = Counter("hexapod_loop_overruns", "Ticks that missed their deadline", registry=r)
        self.response_latency = Histogram(
            "hexapod_response_latency_seconds",
            "Time from a STATE frame received to the SETPOINT written in reply",
            buckets=LATENCY_BUCKETS,
            registry=r,
        )

        self.link_connected = Gauge("hexapod_link_connected", "1 while the MCU link is up", registry=r)
        self.link_frames_rx = Counter("hexapod_link_frames_rx", "Frames decoded from the MCU", registry=r)
        self.link_frames_tx = Counter("hexapod_link_frames_tx", "Frames sent to the MCU", registry=r)
        self.link_crc_errors = Counter("hexapod_link_crc_errors", "Frames dropped for a bad CRC", registry=r)
        self.link_framing_errors = Counter(
            "hexapod_link_framing_errors", "Frames dropped as malformed", registry=r
        )
        self.link_dropped_bytes = Counter(
            "hexapod_link_dropped_bytes", "Bytes discarded while resynchronising", registry=r
        )
        self.link_naks = Counter("hexapod_link_naks", "NAK replies from the MCU", registry=r)
        self.link_reconnects = Counter(
            "hexapod_link_reconnects", "Times the link was re-established", registry=r
        )

        self.faults = Counter("hexapod_faults", "Faults latched, by fault code", ["code"], registry=r)
        self.fault_latched = Gauge("hexapod_fault_latched", "1 while a fault is latched", registry=r)

        self.fk_iterations = Histogram(
            "hexapod_fk_iterations",
            "Newton iterations of forward kinematics per tick",
            buckets=FK_ITERATION_BUCKETS,
            registry=r,
        )
        self.fk_residual = Gauge("hexapod_fk_residual_meters", "Latest FK rod-length residual", registry=r)
        self.tracking_error = Gauge(
            "hexapod_tracking_error_radians",
            "Largest |commanded - measured| drive angle at the latest tick",
            registry=r,
        )

        self._totals: dict[str, tuple[_Total, Callable[[StateSnapshot], int]]] = {
            "ticks": (_Total(self.loop_ticks), lambda s: s.loop.ticks),
            "overruns": (_Total(self.loop_overruns), lambda s: s.loop.overruns),
            "frames_rx": (_Total(self.link_frames_rx), lambda s: s.link.frames_rx),
            "frames_tx": (_Total(self.link_frames_tx), lambda s: s.link.frames_tx),
            "crc_errors": (_Total(self.link_crc_errors), lambda s: s.link.crc_errors),
            "framing_errors": (_Total(self.link_framing_errors), lambda s: s.link.framing_errors),
            "dropped_bytes": (_Total(self.link_dropped_bytes), lambda s: s.link.dropped_bytes),
            "naks": (_Total(self.link_naks), lambda s: s.link.naks),
        }
        self._last_sequence: int | None = None
        self._mode: Mode | None = None
        self._reconnects_called = 0
        self._reconnects_reported = 0
        self._reconnects_counted = 0

    def observe_snapshot(self, snapshot: StateSnapshot) -> None:
        """Update gauges and counters from one snapshot. Seeing the same snapshot twice changes nothing."""
        with self._lock:
            self._set_mode(snapshot.mode)
            self.link_connected.set(1 if snapshot.link.connected else 0)
            self.fault_latched.set(1 if snapshot.fault is not None else 0)
            loop = snapshot.loop
            self.loop_rate.set(loop.rate)
            self.loop_target_rate.set(loop.target_rate)
            self.loop_jitter_p99.set(loop.jitter_p99)
            self.loop_compute_p99.set(loop.compute_p99)
            for total, read in self._totals.values():
                total.update(read(snapshot))
            if snapshot.link.reconnects >= self._reconnects_reported:
                self._reconnects_reported = snapshot.link.reconnects
            self._sync_reconnects()
            if snapshot.tracking_error is not None:
                self.tracking_error.set(snapshot.tracking_error)
            self._observe_fk(snapshot)
            if snapshot.fk is not None:
                self.fk_residual.set(snapshot.fk.residual)

    def observe_tick(self, snapshot: StateSnapshot) -> None:
        """The part of `observe_snapshot` that cannot wait for a scrape: FK iterations, counted per tick.

        For an `on_state` listener when the rest comes from `source` at each scrape: all of `observe_snapshot`
        on every tick cost the control loop ~55 µs (bench/loop.py's profile), this ~5 µs.
        """
        with self._lock:
            self._observe_fk(snapshot)

    def _observe_fk(self, snapshot: StateSnapshot) -> None:
        # The histogram counts ticks: a snapshot re-read between ticks must not count its FK again.
        if snapshot.fk is not None and snapshot.sequence != self._last_sequence:
            self.fk_iterations.observe(snapshot.fk.iterations)
        self._last_sequence = snapshot.sequence

    def observe_response_latency(self, seconds: float) -> None:
        """Record one STATE-received to SETPOINT-written time (seconds)."""
        self.response_latency.observe(seconds)

    def observe_event(self, event: Event) -> None:
        """Count fault events (`EventKind.FAULT`, code in `event.data["code"]`); other kinds are ignored."""
        if event.kind is EventKind.FAULT:
            self.count_fault(str(event.data.get("code", "unknown")))

    def count_fault(self, code: str) -> None:
        """Count one latched fault with the given code (e.g. "tracking_error", "mcu_watchdog")."""
        self.faults.labels(code=code).inc()

    def count_reconnect(self) -> None:
        """Count one re-established link (see the class docstring for how this combines with snapshots)."""
        with self._lock:
            self._reconnects_called += 1
            self._sync_reconnects()

    def render(self) -> tuple[bytes, str]:
        """The exposition text and its content type, for an HTTP response (after `observe_snapshot` of the
        `source`'s latest snapshot, if there is a source)."""
        if self._source is not None:
            self.observe_snapshot(self._source())
        return generate_latest(self.registry), CONTENT_TYPE_LATEST

    async def render_async(self) -> tuple[bytes, str]:
        """`render()` as `service.api.serving.add_metrics_route` takes it (rendering is well under a millisecond)."""
        return self.render()

    def _set_mode(self, mode: Mode) -> None:
        if mode is self._mode:
            return
        if self._mode is not None:
            self.mode.labels(mode=self._mode.value).set(0)
        self.mode.labels(mode=mode.value).set(1)
        self._mode = mode

    def _sync_reconnects(self) -> None:
        target = max(self._reconnects_called, self._reconnects_reported)
        if target > self._reconnects_counted:
            self.link_reconnects.inc(target - self._reconnects_counted)
            self._reconnects_counted = target
