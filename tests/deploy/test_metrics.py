"""Prometheus metrics: rendered text parses, counters follow cumulative totals without going backwards."""

from __future__ import annotations

import dataclasses
import itertools

import httpx
from fastapi import FastAPI
from hypothesis import given
from hypothesis import strategies as st
from prometheus_client import generate_latest
from prometheus_client.parser import text_string_to_metric_families

from service.api.serving import add_metrics_route
from service.metrics import Metrics
from service.model import Event, EventKind, FKInfo, LinkStats, LoopStats, Mode, StateSnapshot


def snapshot(sequence: int = 1, mode: Mode = Mode.ENABLED, **link: int) -> StateSnapshot:
    return StateSnapshot(
        robot="r",
        stamp=1.7e9,
        sequence=sequence,
        mode=mode,
        link=LinkStats(connected=True, port="/dev/hexapod-mcu", **link),  # type: ignore[arg-type]
        loop=LoopStats(target_rate=500.0, rate=498.5, ticks=sequence, overruns=0, jitter_p99=80e-6,
                       compute_p99=150e-6),
        fk=FKInfo(iterations=3, residual=2e-9),
        tracking_error=0.01,
    )


def samples(metrics: Metrics) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
    body, content_type = metrics.render()
    assert content_type.startswith("text/plain")
    out = {}
    for family in text_string_to_metric_families(body.decode()):
        for s in family.samples:
            out[(s.name, tuple(sorted(s.labels.items())))] = s.value
    return out


def value(metrics: Metrics, name: str, **labels: str) -> float:
    return samples(metrics)[(name, tuple(sorted(labels.items())))]


def test_render_parses_and_names_every_metric() -> None:
    m = Metrics(robot="bench-1", version="0.1.0")
    m.observe_snapshot(snapshot(frames_rx=10, frames_tx=9, crc_errors=1))
    families = {f.name: f.type for f in text_string_to_metric_families(m.render()[0].decode())}
    assert families["hexapod_link_frames_rx"] == "counter"
    assert families["hexapod_response_latency_seconds"] == "histogram"
    assert families["hexapod_fk_iterations"] == "histogram"
    assert families["hexapod_mode"] == "gauge"
    for name in ("hexapod_loop_rate_hz", "hexapod_loop_overruns", "hexapod_link_frames_tx",
                 "hexapod_link_crc_errors", "hexapod_link_reconnects", "hexapod_faults"):
        assert name in families
    assert value(m, "hexapod_info", robot="bench-1", version="0.1.0") == 1
    assert value(m, "hexapod_loop_rate_hz") == 498.5
    assert value(m, "hexapod_link_crc_errors_total") == 1


def test_counters_follow_totals_and_never_go_backwards() -> None:
    m = Metrics()
    m.observe_snapshot(snapshot(1, frames_rx=10))
    m.observe_snapshot(snapshot(2, frames_rx=25))
    assert value(m, "hexapod_link_frames_rx_total") == 25
    m.observe_snapshot(snapshot(2, frames_rx=25))  # the same snapshot again changes nothing
    assert value(m, "hexapod_link_frames_rx_total") == 25
    m.observe_snapshot(snapshot(3, frames_rx=4))  # the link object restarted its count
    assert value(m, "hexapod_link_frames_rx_total") == 29
    m.observe_snapshot(snapshot(4, frames_rx=6))
    assert value(m, "hexapod_link_frames_rx_total") == 31


@given(st.lists(st.integers(min_value=0, max_value=10_000), min_size=1, max_size=40))
def test_counter_is_monotonic_for_any_total_sequence(totals: list[int]) -> None:
    m = Metrics()
    seen = []
    for i, total in enumerate(totals):
        m.observe_snapshot(snapshot(i, naks=total))
        seen.append(value(m, "hexapod_link_naks_total"))
    assert all(b >= a for a, b in itertools.pairwise(seen))
    # Each step's increase is the total's rise, or the whole new total after a drop.
    expected = sum(t if i == 0 or t < totals[i - 1] else t - totals[i - 1] for i, t in enumerate(totals))
    assert seen[-1] == expected


def test_one_mode_gauge_is_set_at_a_time() -> None:
    m = Metrics()
    assert all(value(m, "hexapod_mode", mode=mode.value) == 0 for mode in Mode)
    for mode in (Mode.DISABLED, Mode.ENABLED, Mode.FAULT, Mode.DISCONNECTED):
        m.observe_snapshot(snapshot(mode=mode))
        lit = [md for md in Mode if value(m, "hexapod_mode", mode=md.value) == 1]
        assert lit == [mode]
        assert sum(value(m, "hexapod_mode", mode=md.value) for md in Mode) == 1


def test_latency_buckets_resolve_tens_of_microseconds() -> None:
    m = Metrics()
    for seconds in (60e-6, 120e-6, 120e-6, 4e-3):
        m.observe_response_latency(seconds)
    s = samples(m)
    bucket = {float(dict(k[1])["le"]): v for k, v in s.items() if k[0] == "hexapod_response_latency_seconds_bucket"}
    assert bucket[50e-6] == 0
    assert bucket[75e-6] == 1
    assert bucket[100e-6] == 1
    assert bucket[150e-6] == 3
    assert bucket[3e-3] == 3
    assert bucket[5e-3] == 4
    assert value(m, "hexapod_response_latency_seconds_count") == 4


def test_fk_iterations_counted_once_per_tick() -> None:
    m = Metrics()
    snap = snapshot(7)
    m.observe_snapshot(snap)
    m.observe_snapshot(snap)
    m.observe_snapshot(dataclasses.replace(snapshot(8), fk=FKInfo(iterations=12, residual=1e-6)))
    m.observe_snapshot(dataclasses.replace(snapshot(9), fk=None))
    assert value(m, "hexapod_fk_iterations_count") == 2
    assert value(m, "hexapod_fk_iterations_bucket", le="3.0") == 1
    assert value(m, "hexapod_fk_iterations_bucket", le="15.0") == 2


def test_with_a_source_a_scrape_reads_the_latest_snapshot_and_ticks_count_fk_once() -> None:
    latest = [snapshot(1, frames_rx=10)]
    m = Metrics(source=lambda: latest[-1])
    m.observe_tick(latest[-1])
    unscraped = {s.name: s.value for f in text_string_to_metric_families(generate_latest(m.registry).decode())
                 for s in f.samples}
    assert unscraped["hexapod_link_frames_rx_total"] == 0  # ticks feed only the FK histogram
    assert unscraped["hexapod_fk_iterations_count"] == 1
    body, _ = m.render()
    parsed = {s.name: s.value for f in text_string_to_metric_families(body.decode()) for s in f.samples}
    assert parsed["hexapod_link_frames_rx_total"] == 10
    assert parsed["hexapod_fk_iterations_count"] == 1  # the scrape saw the tick's snapshot: not counted again
    latest.append(snapshot(2, frames_rx=25, mode=Mode.FAULT))
    m.observe_tick(latest[-1])
    m.render()
    assert value(m, "hexapod_link_frames_rx_total") == 25
    assert value(m, "hexapod_mode", mode="fault") == 1
    assert value(m, "hexapod_fk_iterations_count") == 2


def test_faults_by_code_from_calls_and_events() -> None:
    m = Metrics()
    m.count_fault("tracking_error")
    m.observe_event(Event(EventKind.FAULT, 1.0, {"code": "tracking_error", "message": "arm 2"}))
    m.observe_event(Event(EventKind.FAULT, 2.0, {"code": "mcu_watchdog"}))
    m.observe_event(Event(EventKind.MODE, 3.0, {"mode": "fault"}))
    assert value(m, "hexapod_faults_total", code="tracking_error") == 2
    assert value(m, "hexapod_faults_total", code="mcu_watchdog") == 1
    assert sum(v for k, v in samples(m).items() if k[0] == "hexapod_faults_total") == 3


def test_reconnects_from_calls_and_snapshots_are_not_double_counted() -> None:
    m = Metrics()
    m.count_reconnect()
    m.count_reconnect()
    assert value(m, "hexapod_link_reconnects_total") == 2
    m.observe_snapshot(snapshot(1, reconnects=2))  # the same two, as the link reports them
    assert value(m, "hexapod_link_reconnects_total") == 2
    m.observe_snapshot(snapshot(2, reconnects=3))  # one the link counted but nobody called for
    assert value(m, "hexapod_link_reconnects_total") == 3


def test_two_instances_do_not_share_a_registry() -> None:
    a, b = Metrics(), Metrics()
    a.count_fault("x")
    a.observe_snapshot(snapshot(frames_tx=5))
    assert value(a, "hexapod_faults_total", code="x") == 1
    assert ("hexapod_faults_total", (("code", "x"),)) not in samples(b)
    assert value(b, "hexapod_link_frames_tx_total") == 0


async def test_metrics_route_serves_the_registry() -> None:
    app = FastAPI()
    m = Metrics()
    add_metrics_route(app, m.render_async)
    m.observe_snapshot(snapshot(frames_rx=42))
    async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://test") as client:
        response = await client.get("/metrics")
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("text/plain")
    parsed = {s.name: s.value for f in text_string_to_metric_families(response.text) for s in f.samples}
    assert parsed["hexapod_link_frames_rx_total"] == 42
