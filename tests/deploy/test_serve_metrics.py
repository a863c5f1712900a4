"""`hexapod serve`'s /metrics over the real HTTP server: every family with its type, and figures that agree with
/v1/state and the simulated MCU.

Each test starts the real daemon in a child process with `$NOTIFY_SOCKET` naming an AF_UNIX datagram socket the
test listens on (what systemd does for `Type=notify`) and `$WATCHDOG_USEC` set, as `WatchdogSec=` does
(tests/deploy/systemd.py, its `serve` and `sim` fixtures through conftest.py). The daemon's link goes over real TCP
to the simulated STM32 (`TcpSimulator`, in this process, so its device state can be read); HTTP is a real uvicorn
socket and Zenoh a real session, both on free 127.0.0.1 ports.
"""

from __future__ import annotations

from collections.abc import Callable

import pytest
from prometheus_client.parser import text_string_to_metric_families

from service.sim import TcpSimulator
from tests.deploy.systemd import Served, eventually


def test_metrics_over_the_real_http_server(serve: Callable[..., Served], sim: TcpSimulator) -> None:
    d = serve(link=sim.url, zenoh=False)
    d.ready()
    d.post("/v1/enable")
    eventually(lambda: sim.stats().setpoints_applied > 50, 5.0, "SETPOINTs applied by the MCU")
    crc_before = d.state()["link"]["crc_errors"]
    sim.faults.corrupt_next_frame("tx")
    eventually(lambda: d.state()["link"]["crc_errors"] > crc_before, 5.0, "the corrupted frame to be counted")

    # The loop summary is refreshed twice a second; wait for one with ticks in it.
    eventually(lambda: d.state()["loop"]["rate_hz"] > 0, 5.0, "a loop summary")
    r = d.http.get("/metrics")
    state = d.state()  # after the scrape: its totals are at least the scraped ones
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/plain")
    families = {f.name: f for f in text_string_to_metric_families(r.text)}
    value = {s.name: s.value for f in families.values() for s in f.samples if s.name != "hexapod_mode"}
    modes = {s.labels["mode"]: s.value for s in families["hexapod_mode"].samples}

    assert families["hexapod_response_latency_seconds"].type == "histogram"
    assert families["hexapod_fk_iterations"].type == "histogram"
    for name in ("hexapod_loop_overruns", "hexapod_link_frames_rx", "hexapod_link_crc_errors",
                 "hexapod_link_reconnects", "hexapod_faults"):
        assert families[name].type == "counter", name
    # The loop's own figure, measured on the MCU's timestamps: what /v1/state said next (the same summary, made at
    # most every 0.5 s), not the nominal 500, which a simulator starved in this test's process on a loaded machine
    # does not keep (it skips the ticks it missed).
    assert value["hexapod_loop_rate_hz"] == pytest.approx(state["loop"]["rate_hz"], rel=0.05)
    assert 0 < value["hexapod_loop_rate_hz"] <= 500 * 1.05
    assert value["hexapod_loop_target_rate_hz"] == 500
    assert 0 < value["hexapod_response_latency_seconds_count"] <= sim.stats().setpoints_applied
    inf_bucket = [s.value for s in families["hexapod_response_latency_seconds"].samples
                  if s.name.endswith("_bucket") and s.labels["le"] == "+Inf"]
    assert inf_bucket == [value["hexapod_response_latency_seconds_count"]]
    assert value["hexapod_fk_iterations_count"] > 0
    assert 0 < value["hexapod_link_frames_rx_total"] <= state["link"]["frames_rx"]
    assert value["hexapod_link_crc_errors_total"] == state["link"]["crc_errors"] == crc_before + 1
    assert value["hexapod_loop_overruns_total"] <= state["loop"]["overruns"]
    assert value["hexapod_link_reconnects_total"] == 0
    assert modes["enabled"] == 1 and sum(modes.values()) == 1
    assert value["hexapod_link_connected"] == 1
