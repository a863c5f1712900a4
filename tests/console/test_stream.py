"""The console's state stream (`service.api.stream`) and its routes, against a real controller on the simulator
and a real uvicorn on 127.0.0.1: one reader for every browser, at most 50 reads a second, the daemon's own events
(derived from the states where there is no event source), the observe token and the page's own origin, and the
page's files under a Content-Security-Policy."""

from __future__ import annotations

import asyncio
import itertools
import json
from collections.abc import AsyncIterator
from typing import Any

import httpx
import pytest

from service.access import HttpAccess
from service.api import create_app
from service.api.contract import State, Unavailable
from service.api.routes.console import CSP
from service.api.stream import MAX_RATE_HZ, StateStream, derive_events
from service.daemon import EventLog
from service.model import Event, EventKind
from tests.api.conftest import running_daemon
from tests.api.server import serve

OBSERVE, COMMAND = "observe-console-token", "command-console-token"


def _state(sequence: int, mode: str = "disabled", *, fault: Any = None, goal: Any = None,
           connected: bool = True) -> State:
    return {"stamp": 1000.0 + sequence, "sequence": sequence, "mode": mode, "fault": fault, "goal": goal,
            "link": {"connected": connected}}


async def _events(response: httpx.Response) -> AsyncIterator[tuple[str, Any]]:
    """(event, data) of a server-sent event stream, as they arrive."""
    kind, data = "message", ""
    async for line in response.aiter_lines():
        if line.startswith("event: "):
            kind = line[7:]
        elif line.startswith("data: "):
            data += line[6:]
        elif not line:
            if data:
                yield kind, json.loads(data)
            kind, data = "message", ""


def test_events_are_what_changed_between_two_states() -> None:
    goal = {"id": "g1", "pose": {"x": 1.0}, "duration": 0.5}
    assert derive_events(None, _state(1)) == []
    assert derive_events(_state(1), _state(2)) == []
    events = derive_events(_state(1), _state(2, "moving", goal=goal))
    assert [e["kind"] for e in events] == ["mode", "goal_accepted"]
    assert events[0] | {"stamp": None} == {"kind": "mode", "mode": "moving", "previous": "disabled", "stamp": None}
    assert events[1]["id"] == "g1" and events[1]["duration"] == 0.5
    fault = {"code": "tracking_error", "message": "drive 0 ..."}
    events = derive_events(_state(2, "moving", goal=goal), _state(3, "fault", fault=fault, connected=False))
    assert [e["kind"] for e in events] == ["link", "mode", "fault", "goal_ended"]
    assert events[2]["message"] == "drive 0 ..." and events[3]["id"] == "g1"
    replaced = derive_events(_state(3, goal=goal), _state(4, goal={**goal, "id": "g2"}))
    assert [(e["kind"], e["id"]) for e in replaced] == [("goal_ended", "g1"), ("goal_accepted", "g2")]


def test_the_event_log_numbers_the_events_and_keeps_the_last_ones() -> None:
    log = EventLog("r")
    assert log.since(None) == {"last": 0, "events": []}
    for i in range(300):
        log.record(Event(EventKind.MODE, 1000.0 + i, {"mode": "enabled", "previous": "disabled", "reason": str(i)}))
    assert log.since(None) == {"last": 300, "events": []}  # where to start, not the backlog
    newest = log.since(297)["events"]
    assert [e["reason"] for e in newest] == ["297", "298", "299"]
    assert newest[0] == {"robot": "r", "kind": "mode", "stamp": 1297.0, "mode": "enabled", "previous": "disabled",
                         "reason": "297"}
    kept = log.since(0)["events"]
    assert len(kept) == 256 and kept[0]["reason"] == "44"  # the oldest are gone
    assert log.since(301) == {"last": 300, "events": []}  # a number from another daemon: start over


async def test_the_daemons_events_are_streamed_once_each_with_the_links_derived() -> None:
    states = iter([_state(1), _state(2), _state(3, connected=False), *(_state(4) for _ in range(1000))])
    log = EventLog("r")
    asked: list[int | None] = []

    async def read() -> State:
        return next(states)

    async def read_events(after: int | None) -> dict[str, Any]:
        asked.append(after)
        if len(asked) == 2:  # between the first and second reads
            log.record(Event(EventKind.GOAL_FINISHED, 5.0, {"id": "g1", "result": "arrived"}))
        return log.since(after)

    stream = StateStream(read, read_events=read_events, rate_hz=MAX_RATE_HZ)
    subscription = stream.subscribe()
    got: list[dict[str, Any]] = []
    async with asyncio.timeout(10):
        async for chunk in subscription:
            for part in chunk.split(b"\n\n"):
                if part.startswith(b"event: event\n"):
                    got.append(json.loads(part.split(b"data: ", 1)[1]))
            if len(asked) >= 6:
                break
    subscription.close()
    await stream.close()
    assert asked[:4] == [None, 0, 1, 1]  # each read asks after the last one it got
    assert got == [{"robot": "r", "kind": "goal_finished", "stamp": 5.0, "id": "g1", "result": "arrived"},
                   {"kind": "link", "stamp": 1003.0, "connected": False},
                   {"kind": "link", "stamp": 1004.0, "connected": True}]


async def test_a_real_daemons_mode_change_reaches_the_stream_with_its_reason() -> None:
    async with running_daemon(None) as d:
        app = create_app(d.controller)
        async with serve(app) as url, httpx.AsyncClient(base_url=url, timeout=20.0) as client:
            events: list[dict[str, Any]] = []
            async with client.stream("GET", "/v1/stream", headers={"Origin": url}) as response:
                assert response.status_code == 200
                async for kind, data in _events(response):
                    if kind == "state" and not events and data["mode"] == "disabled":
                        assert (await client.post("/v1/enable")).status_code == 200
                    if kind == "event":
                        events.append(data)
                    if any(e["kind"] == "mode" and e["mode"] == "enabled" for e in events):
                        break
            mode = next(e for e in events if e["kind"] == "mode")
            assert mode["previous"] == "disabled" and mode["reason"] == "enabled by request"
        await app.state.stream.close()


async def test_one_reader_serves_every_subscriber_at_most_50_times_a_second() -> None:
    loop = asyncio.get_running_loop()
    read_at: list[float] = []

    async def read() -> State:
        read_at.append(loop.time())
        return _state(len(read_at))  # a new tick every read, as at 500 Hz

    stream = StateStream(read)
    subscriptions = [stream.subscribe() for _ in range(3)]
    got: list[list[bytes]] = [[] for _ in subscriptions]

    async def take(i: int) -> None:
        async for chunk in subscriptions[i]:
            got[i].append(chunk)
            if sum(c.count(b"event: state") for c in got[i]) >= 20:
                return

    await asyncio.wait_for(asyncio.gather(*(take(i) for i in range(3))), 30)
    for subscription in subscriptions:
        subscription.close()
    await stream.close()
    assert stream.subscribers == 0
    # One read per period for all three, not one each; and never two reads closer than the period.
    assert len(read_at) == stream.reads and stream.reads < 20 * 2
    gaps = [b - a for a, b in itertools.pairwise(read_at)]
    assert min(gaps) >= 1 / MAX_RATE_HZ * 0.95, gaps
    assert got[0][0].startswith(b"retry: ")


async def test_a_slow_subscriber_gets_the_newest_state_not_a_backlog() -> None:
    count = 0

    async def read() -> State:
        nonlocal count
        count += 1
        return _state(count)

    stream = StateStream(read)
    subscription = stream.subscribe()
    chunks = aiter(subscription)
    await anext(chunks)  # the retry line
    while stream.reads < 10:
        await asyncio.sleep(0.02)
    body = await anext(chunks)
    subscription.close()
    await stream.close()
    states = [json.loads(line[6:]) for line in body.decode().splitlines() if line.startswith("data: ")]
    assert len(states) == 1 and states[0]["sequence"] >= 10


async def test_a_daemon_that_does_not_answer_ends_every_stream_naming_why() -> None:
    async def read() -> State:
        raise Unavailable("the daemon's control process is gone")

    stream = StateStream(read)
    subscription = stream.subscribe()
    chunks = [chunk async for chunk in subscription]
    assert b"event: unavailable" in chunks[-1] and b"control process is gone" in chunks[-1]
    await stream.close()
    with pytest.raises(ValueError, match="rate_hz"):
        StateStream(read, rate_hz=MAX_RATE_HZ * 2)


async def test_the_stream_needs_the_observe_token_and_the_pages_own_origin() -> None:
    access = HttpAccess(command_token=COMMAND, observe_token=OBSERVE)
    async with running_daemon(None) as d:
        app = create_app(d.controller, access=access)
        async with serve(app) as url, httpx.AsyncClient(base_url=url, timeout=20.0) as client:
            refused = await client.get("/v1/stream")
            assert refused.status_code == 401 and refused.json()["detail"]["error"] == "unauthorized"
            foreign = await client.get("/v1/stream", headers={"Authorization": f"Bearer {OBSERVE}",
                                                              "Origin": "http://evil.example"})
            assert foreign.status_code == 403 and foreign.json()["detail"]["error"] == "forbidden_origin"
            rebinding = await client.get("/v1/stream", headers={"Host": "evil.example"})
            assert rebinding.status_code == 400
            headers = {"Authorization": f"Bearer {OBSERVE}", "Origin": url}
            states: list[dict[str, Any]] = []
            async with client.stream("GET", "/v1/stream", headers=headers) as response:
                assert response.status_code == 200
                assert response.headers["content-type"].startswith("text/event-stream")
                async for kind, data in _events(response):
                    if kind == "state":
                        states.append(data)
                    if len(states) == 5:
                        break
            assert all(s["robot"] == d.controller.robot and s["mode"] == "disabled" for s in states)
            assert [s["sequence"] for s in states] == sorted({s["sequence"] for s in states})
        await app.state.stream.close()


async def test_the_page_and_its_files_carry_the_csp_and_nothing_else_is_served() -> None:
    async with running_daemon(None) as d:
        app = create_app(d.controller, access=HttpAccess(command_token=COMMAND))
        async with serve(app) as url, httpx.AsyncClient(base_url=url, timeout=20.0) as client:
            page = await client.get("/")  # no token: the page is what asks for one
            assert page.status_code == 200 and page.headers["content-security-policy"] == CSP
            assert "default-src 'self'" in CSP and "<script type=\"module\"" in page.text
            for path in ("/console/console.js", "/console/vendor/three.module.js", "/console/vendor/uPlot.min.css",
                         "/console/vendor/three.LICENSE"):
                r = await client.get(path)
                assert r.status_code == 200 and r.headers["content-security-policy"] == CSP, path
            assert (await client.get("/console/vendor/three.module.js")).headers["content-type"].startswith(
                "text/javascript")
            for missing in ("/console/nothing.js", "/console/..%2Fapp.py", "/console/vendor/..%2F..%2F__init__.py"):
                r = await client.get(missing)
                assert r.status_code == 404 and r.json()["detail"]["error"] == "not_found", missing
            assert (await client.get("/v1/state")).status_code == 401  # the data still needs the token
