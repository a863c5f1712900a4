"""The commands, declared once (`service.commands`): every front end is made from the declarations.

What is checked: each REST route, channel call, answer in the daemon and CLI subcommand is a declaration's (a
declaration added here gets all four, with no other code); what the daemon answers is checked against the
declared result, and one that does not fit is a 500 in either process, never passed on; the channel's
fingerprint changes with a request or result type; the declared refusals are the ones the daemon's table gives;
and the one-process mode (``HEXAPOD_HTTP=inline``) runs the same commands.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import io
import json
import subprocess
import sys
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi import FastAPI
from pydantic import BaseModel, Field

from kinematics import Geometry
from service import client
from service.access import HttpAccess
from service.api import create_app
from service.api.client import RemoteController
from service.api.routes._responses import ANSWERS
from service.api.routes.commands import POST_ANSWERS, build_routers
from service.api.wire import CALLS, CHANNEL, WorkerConfig, _fingerprint, calls
from service.commands import COMMANDS, Cli, Command, Refusals, ResultMismatch, by_name, check_result
from service.daemon import HttpProcess, answers
from service.daemon.refusals import STATUSES
from service.model import GoalAccepted, Mode
from service.schemas import GoalAcceptedOut
from tests.api.remote_process import channel_pair
from tests.served import serve, stop

HOME = {"x": 0.0, "y": 0.0, "z": 153.0, "roll": 0.0, "pitch": 0.0, "yaw": 0.0}
# A command no one has written: declared here, and nowhere else.
HOLD = Command("hold", "/v1/hold", "Hold where the platform is", errors=(Refusals(409, ("not_enabled",)),),
               cli=Cli("hold", "hold where the platform is"))


class Controller:
    """A controller that notes its commands; `answer` is what each returns (None, as the real ones do)."""

    robot = "r"
    geometry = Geometry.default()

    def __init__(self, answer: Any = None, accepted: Any = None) -> None:
        self.calls: list[str] = []
        self.answer = answer
        self.accepted = accepted if accepted is not None else GoalAccepted("g-2", 1.25)

    def add_listener(self, **_: Any) -> Any:
        return lambda: None

    async def read_snapshot(self) -> Any:
        raise AssertionError("no state read expected")

    async def _noted(self, name: str) -> Any:
        self.calls.append(name)
        return self.answer

    async def enable(self) -> Any:
        return await self._noted("enable")

    async def hold(self) -> Any:
        return await self._noted("hold")

    async def submit_goal(self, pose: Any, *, duration: float | None = None, relative: bool = False) -> Any:
        self.calls.append("submit_goal")
        return self.accepted


async def _render() -> tuple[bytes, str]:
    return b"", "text/plain"


@contextlib.asynccontextmanager
async def _channel(controller: Controller, commands: tuple[Command, ...] = COMMANDS) -> AsyncIterator[
        RemoteController]:
    """The HTTP process's `RemoteController` and the daemon's `HttpProcess` answering it, over a socket pair."""
    async with channel_pair() as (remote, peer_reader, peer_writer):
        config = WorkerConfig("127.0.0.1", 0, None, "r", Geometry.default(), "warning", "text")
        http = HttpProcess(config, controller, _render, commands=commands)  # type: ignore[arg-type]
        http._writer = peer_writer  # the daemon's end, without a worker process
        tasks = [asyncio.create_task(http._serve(peer_reader)),
                 asyncio.create_task(remote.run(lambda message: None))]
        try:
            yield remote
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)


# ------------------------------------------------------------------------------------------- the front ends


def test_each_route_is_a_declaration_with_its_summary_status_models_and_refusals() -> None:
    schema = create_app(Controller()).openapi()  # type: ignore[arg-type]
    commands = {(method, path) for path, item in schema["paths"].items() for method, operation in item.items()
                if operation["tags"] == ["commands"]}
    assert commands == {(c.method.lower(), c.path) for c in COMMANDS}
    for command in COMMANDS:
        operation = schema["paths"][command.path][command.method.lower()]
        assert operation["summary"] == command.summary
        success = operation["responses"][str(command.status)]["content"]["application/json"]["schema"]
        assert success == {"$ref": f"#/components/schemas/{command.response.__name__}"}
        assert list(operation["responses"]) == [str(command.status), *sorted(
            str(s) for s in {*POST_ANSWERS, *(r.status for r in command.errors)})]
        body = operation.get("requestBody", {}).get("content", {}).get("application/json", {}).get("schema")
        assert body == (None if command.request is None else {"$ref": f"#/components/schemas/"
                                                                      f"{command.request.__name__}"})
        for refusals in command.errors:  # a route's own entry, or the one every route shares
            entry = operation["responses"][str(refusals.status)]
            assert entry["description"] == (refusals.description or ANSWERS[refusals.status]["description"])


def test_the_channel_calls_and_remote_methods_are_the_declarations() -> None:
    assert CALLS == calls(COMMANDS) >= {c.name for c in COMMANDS}
    assert all(callable(getattr(RemoteController, c.name)) for c in COMMANDS)
    assert set(answers(Controller(), _render)) == CALLS  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="two commands named 'hold'"):
        by_name((HOLD, HOLD))
    with pytest.raises(ValueError, match="read_events"):
        calls((*COMMANDS, Command("read_events", "/v1/x", "x", errors=())))


async def test_a_new_declaration_gets_a_route() -> None:
    app = FastAPI()
    app.state.access = HttpAccess()
    controller = Controller()

    class Api:
        """The app's plain-data API, as far as a command route uses it."""

        async def command(self, command: Command, request: Any) -> Any:
            controller.calls.append(command.name)
            return None

        async def read_state(self) -> dict[str, Any]:
            return {"mode": "enabled"}

    app.state.api = Api()
    for router in build_routers((*COMMANDS, HOLD)).values():
        app.include_router(router)
    operation = app.openapi()["paths"]["/v1/hold"]["post"]
    assert operation["operationId"] == "post_hold_v1_hold_post" and operation["summary"] == HOLD.summary
    async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://127.0.0.1") as http:
        answer = await http.post("/v1/hold")
    assert (answer.status_code, answer.json(), controller.calls) == (200, {"mode": "enabled"}, ["hold"])


async def test_a_new_declaration_gets_a_channel_call_answered_by_the_controller_method_of_its_name() -> None:
    assert "hold" in calls((*COMMANDS, HOLD)) and "hold" not in CALLS
    controller = Controller()
    async with _channel(controller, (*COMMANDS, HOLD)) as remote:
        assert await remote.command(HOLD, None) is None
    assert controller.calls == ["hold"]


class CoreOnly(Controller):
    """A controller with no method of a new command's name: the daemon runs it as the core's, by name."""

    hold = None  # type: ignore[assignment]

    async def run(self, name: str, **arguments: Any) -> Any:
        self.calls.append(f"run {name}")
        return self.answer


async def test_a_new_declaration_without_a_controller_method_runs_as_the_cores_command() -> None:
    controller = CoreOnly()
    async with _channel(controller, (*COMMANDS, HOLD)) as remote:
        assert await remote.command(HOLD, None) is None
    assert controller.calls == ["run hold"]


def test_a_new_declaration_gets_a_subcommand(monkeypatch: pytest.MonkeyPatch) -> None:
    parser = argparse.ArgumentParser(prog="hexapod")
    added = client.add_parsers(parser.add_subparsers(dest="command", required=True), (*COMMANDS, HOLD))
    assert added == ["state", "enable", "disable", "stop", "reset", "hold", "move"]
    sent: list[tuple[str, str, Any]] = []

    def request(method: str, url: str, body: Any, token: str | None) -> tuple[int, Any]:
        sent.append((method, url, body))
        return 200, {"mode": "enabled"}

    monkeypatch.setattr(client, "_request", request)
    out = io.StringIO()
    assert client.run(parser.parse_args(["hold", "--url", "http://robot:8000/"]), out=out) == client.EXIT_OK
    assert sent == [("POST", "http://robot:8000/v1/hold", None)] and out.getvalue() == "mode: enabled\n"


def test_the_cli_builds_each_request_body_from_its_declaration(monkeypatch: pytest.MonkeyPatch) -> None:
    parser = argparse.ArgumentParser(prog="hexapod")
    client.add_parsers(parser.add_subparsers(dest="command", required=True))
    sent: list[Any] = []

    def request(method: str, url: str, body: Any, token: str | None) -> tuple[int, Any]:
        sent.append((method, url.removeprefix(client.DEFAULT_URL), body))
        return (202, {"id": "g", "duration": 0.5}) if body else (200, {"mode": "disabled"})

    monkeypatch.setattr(client, "_request", request)
    out = io.StringIO()
    for argv in (["move", "1", "2", "150", "0", "-5", "3"], ["move", "0", "0", "1", "0", "0", "0", "--duration", "2",
                                                            "--relative"], ["stop"]):
        assert client.run(parser.parse_args(argv), out=out) == client.EXIT_OK
    pose = {"x": 1.0, "y": 2.0, "z": 150.0, "roll": 0.0, "pitch": -5.0, "yaw": 3.0}
    assert sent == [
        ("POST", "/v1/goal", {"pose": pose, "relative": False}),  # no duration given: none sent
        ("POST", "/v1/goal", {"pose": {**dict.fromkeys(pose, 0.0), "z": 1.0}, "duration": 2.0, "relative": True}),
        ("POST", "/v1/stop", None),
    ]
    lines = out.getvalue().splitlines()
    assert lines == ["goal g accepted, duration 0.500 s"] * 2 + ["mode: disabled"]


# ------------------------------------------------------------------------------------- what the daemon answers


async def test_the_daemon_runs_each_declared_command_as_the_controller_method_of_its_name() -> None:
    controller = Controller()
    table = answers(controller, _render)  # type: ignore[arg-type]
    assert await table["enable"]() is None
    accepted = await table["submit_goal"](pose=HOME, duration=1.0, relative=False)
    assert accepted == {"id": "g-2", "duration": 1.25} and controller.calls == ["enable", "submit_goal"]
    with pytest.raises(TypeError, match="takes no request"):
        await table["enable"](pose=HOME)


@pytest.mark.parametrize(
    ("command", "answer", "accepted"),
    [("enable", "enabled", None), ("submit_goal", None, GoalAccepted(7, 1.0)),  # type: ignore[arg-type]
     ("submit_goal", None, GoalAccepted("g", float("nan"))), ("submit_goal", None, {"id": "g"})],
    ids=["enable answers something", "an id not a string", "a NaN duration", "a field missing"],
)
async def test_an_answer_that_does_not_fit_its_declaration_is_a_500_in_either_process(
    command: str, answer: Any, accepted: Any
) -> None:
    declared = by_name(COMMANDS)[command]
    request = None if declared.request is None else {"pose": HOME}
    with pytest.raises(ResultMismatch, match=command):
        await answers(Controller(answer, accepted), _render)[command](**(request or {}))  # type: ignore[arg-type]
    async with _channel(Controller(answer, accepted)) as remote:
        in_process = create_app(Controller(answer, accepted))  # type: ignore[arg-type]
        for app in (in_process, create_app(remote)):
            async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://127.0.0.1") as http:
                reply = await http.post(declared.path, json=request)
            detail = reply.json()["detail"]
            assert reply.status_code == 500 and detail["error"] == "internal", reply.text
            assert detail["message"].startswith(f"internal error: ResultMismatch: {command}")


def test_a_result_is_checked_as_json_against_its_model() -> None:
    goal = by_name(COMMANDS)["submit_goal"]
    assert check_result(goal, {"id": "g", "duration": 0.30000000000000004}) == {"id": "g", "duration": 0.3}
    with pytest.raises(ResultMismatch):
        check_result(goal, {"id": "g", "duration": "0.3"})  # a string is no number, in JSON either
    assert check_result(by_name(COMMANDS)["stop"], None) is None


def test_the_declared_refusals_are_the_refusal_tables() -> None:
    for command in COMMANDS:
        assert {r.status for r in command.errors} >= {409, 503}, command.name
        for refusals in command.errors:
            assert {STATUSES[code] for code in refusals.codes} == {refusals.status}, (command.name, refusals)


# ------------------------------------------------------------------------------------------------ the channel


class _Accepted(BaseModel):
    id: str
    duration: float
    eta: float = Field(description="A field the daemon would add [s]")


def test_the_fingerprint_covers_the_commands_request_and_result_types() -> None:
    assert CHANNEL.endswith(_fingerprint()) and _fingerprint(COMMANDS) == _fingerprint(reversed(COMMANDS))
    goal = by_name(COMMANDS)["submit_goal"]
    others = [c for c in COMMANDS if c is not goal]

    class Goal(BaseModel):
        pose: dict[str, float]

    changed = {
        "result": dataclasses.replace(goal, result=_Accepted),
        "request": dataclasses.replace(goal, request=Goal),
        "no result": dataclasses.replace(goal, result=None),
        "name": dataclasses.replace(goal, name="goal"),
    }
    prints = {what: _fingerprint([*others, command]) for what, command in changed.items()}
    assert len({_fingerprint(), *prints.values()}) == 1 + len(prints), prints
    # What only the REST API and the CLI see is not the channel's business.
    assert _fingerprint([*others, dataclasses.replace(goal, summary="another", cli=None)]) == _fingerprint()
    assert GoalAcceptedOut is goal.result


# ------------------------------------------------------------------------------------------ imports, processes


def test_the_declarations_and_the_daemon_load_no_web_framework_and_the_declarations_no_numpy() -> None:
    probe = ("import sys; import service.commands, service.api.wire; "
             "a = sorted(m for m in ('numpy', 'kinematics', 'fastapi', 'starlette', 'uvicorn') if m in sys.modules); "
             "import service.daemon.lifecycle; "
             "b = sorted(m for m in ('fastapi', 'starlette', 'uvicorn') if m in sys.modules); print(a, b)")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "[] []", out.stdout + out.stderr


def test_the_inline_http_mode_runs_the_same_commands(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HEXAPOD_HTTP", "inline")  # the REST API on the daemon's own loop, through LocalAPI
    served = serve(tmp_path, ["--no-zenoh"])
    try:
        assert "REST API on the main event loop" in served.logs()
        assert served.request("POST", "/v1/enable") == (200, {"mode": Mode.ENABLED.value})
        home = served.request("GET", "/v1/geometry")[1]["home"]
        status, accepted = served.request("POST", "/v1/goal", {"pose": {**home, "x": home["x"] + 2.0}})
        assert status == 202 and accepted["duration"] > 0 and json.dumps(accepted)
        status, refused = served.request("POST", "/v1/goal", {"pose": {**home, "z": home["z"] + 150.0}})
        assert status == 422 and refused["detail"]["error"] == "unreachable"
        assert served.request("POST", "/v1/disable") == (200, {"mode": Mode.DISABLED.value})
        assert served.request("POST", "/v1/stop")[0] == 409
    finally:
        stop(served)
