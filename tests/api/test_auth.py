"""The two token scopes, on every route, against a real uvicorn around the real controller on the simulator.

With tokens configured: the probes answer anyone; every other route needs a token (401 without one or with a
wrong one, with the Bearer challenge); the observe token reads (state, pose, geometry, kinematics, metrics,
docs, the OpenAPI document) and gets 403 on commands; the command token does everything.
"""

from __future__ import annotations

import contextlib
import secrets
from collections.abc import AsyncIterator

import httpx
from fastapi.routing import APIRoute

from service.access import HttpAccess
from service.api import create_app
from service.api.security import TokenScope, scope_of
from service.api.serving import add_metrics_route
from service.metrics import Metrics
from tests.api.conftest import running_daemon
from tests.api.server import serve

COMMAND = secrets.token_urlsafe(32)
OBSERVE = secrets.token_urlsafe(32)
TOKENS = HttpAccess(command_token=COMMAND, observe_token=OBSERVE)
JSON = {"Content-Type": "application/json"}
HOME = {"x": 0, "y": 0, "z": 153, "roll": 0, "pitch": 0, "yaw": 0}

# Every route, by what it needs: (method, path, body).
PROBES = [("GET", "/healthz", None), ("GET", "/readyz", None)]
READS = [
    ("GET", "/v1/state", None), ("GET", "/v1/pose", None), ("GET", "/v1/geometry", None),
    ("POST", "/v1/kinematics/inverse", {"pose": HOME}),
    ("POST", "/v1/kinematics/forward", {"drive_angles": [0, 0, 0, 0, 0, 0]}),
    ("GET", "/metrics", None), ("GET", "/openapi.json", None), ("GET", "/docs", None), ("GET", "/redoc", None),
    ("GET", "/docs/assets/swagger-ui.css", None),
]
# Commands in an order that leaves the robot as it was: the goal is refused (409, not enabled) after a
# disable, which still shows the token was accepted.
COMMANDS = [
    ("POST", "/v1/enable", None), ("POST", "/v1/stop", None), ("POST", "/v1/disable", None),
    ("POST", "/v1/goal", {"pose": HOME}), ("POST", "/v1/reset", None),
]


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


@contextlib.asynccontextmanager
async def api_with(access: HttpAccess) -> AsyncIterator[httpx.AsyncClient]:
    """The simulator, the controller, `create_app(access=...)` with /metrics, in uvicorn; a client to it."""
    async with running_daemon(None) as d:
        app = create_app(d.controller, access=access)
        add_metrics_route(app, Metrics(source=d.controller.snapshot).render_async)
        async with serve(app) as url, httpx.AsyncClient(base_url=url, timeout=20.0) as client:
            yield client


async def call(client: httpx.AsyncClient, method: str, path: str, body: object, headers: dict[str, str]
               ) -> httpx.Response:
    return await client.request(method, path, json=body, headers=headers | JSON if method == "POST" else headers)


async def test_without_a_token_only_the_probes_answer() -> None:
    async with api_with(TOKENS) as client:
        for method, path, body in PROBES:
            r = await call(client, method, path, body, {})
            assert r.status_code == 200, (path, r.text)
        for headers in ({}, bearer("not-" + COMMAND), {"Authorization": f"Basic {COMMAND}"}):
            for method, path, body in READS + COMMANDS:
                r = await call(client, method, path, body, headers)
                assert r.status_code == 401, (path, headers, r.text)
                assert r.headers["www-authenticate"].startswith("Bearer"), path
                assert r.json()["detail"]["error"] == "unauthorized", path


async def test_the_observe_token_reads_and_is_refused_commands() -> None:
    async with api_with(TOKENS) as client:
        for method, path, body in PROBES + READS:
            r = await call(client, method, path, body, bearer(OBSERVE))
            assert r.status_code == 200, (path, r.text)
        for method, path, body in COMMANDS:
            r = await call(client, method, path, body, bearer(OBSERVE))
            assert r.status_code == 403, (path, r.text)
            assert r.json()["detail"] == {
                "error": "forbidden", "scope": "observe", "needed": "command",
                "message": f"{method} {path} needs the command token; the observe token only reads"}
        state = (await client.get("/v1/state", headers=bearer(OBSERVE))).json()
        assert state["mode"] == "disabled", "nothing the observe token sent moved the robot"


async def test_the_command_token_does_everything() -> None:
    async with api_with(TOKENS) as client:
        for method, path, body in PROBES + READS:
            r = await call(client, method, path, body, bearer(COMMAND))
            assert r.status_code == 200, (path, r.text)
        answers = {}
        for method, path, body in COMMANDS:
            r = await call(client, method, path, body, bearer(COMMAND))
            answers[path] = r.status_code
        assert answers == {"/v1/enable": 200, "/v1/stop": 200, "/v1/disable": 200, "/v1/goal": 409,
                           "/v1/reset": 200}
        assert (await client.get("/v1/state", headers=bearer(COMMAND))).json()["mode"] == "disabled"


async def test_a_command_token_alone_makes_reads_need_it_too() -> None:
    # The single `http.token` of before: the command token; with it set, reads are no longer open.
    async with api_with(HttpAccess(command_token=COMMAND)) as client:
        assert (await client.get("/v1/state")).status_code == 401
        assert (await client.get("/v1/state", headers=bearer(COMMAND))).status_code == 200
        assert (await client.get("/healthz")).status_code == 200
        enabled = await client.post("/v1/enable", headers=bearer(COMMAND) | JSON)
        assert enabled.status_code == 200 and enabled.json() == {"mode": "enabled"}
        assert (await client.post("/v1/disable", headers=bearer(COMMAND) | JSON)).status_code == 200


async def test_without_tokens_everything_is_open_and_no_authentication_is_documented() -> None:
    async with api_with(HttpAccess()) as client:
        for method, path, body in PROBES + READS:
            r = await call(client, method, path, body, {})
            assert r.status_code == 200, (path, r.text)
        openapi = (await client.get("/openapi.json")).json()
        assert "securitySchemes" not in openapi.get("components", {})
        assert not any("security" in op for ops in openapi["paths"].values() for op in ops.values())


async def test_with_tokens_the_openapi_document_declares_bearer_on_every_route_but_the_probes() -> None:
    async with api_with(TOKENS) as client:
        openapi = (await client.get("/openapi.json", headers=bearer(OBSERVE))).json()
    assert openapi["components"]["securitySchemes"]["bearer"] == {
        "type": "http", "scheme": "bearer", "description": openapi["components"]["securitySchemes"]["bearer"].get(
            "description")}
    for path, operations in openapi["paths"].items():
        for method, op in operations.items():
            if path in ("/healthz", "/readyz"):
                assert "security" not in op, path
            else:
                assert op.get("security") == [{"bearer": []}], (method, path)
                assert "401" in op["responses"], (method, path)
    assert "403" in openapi["paths"]["/v1/enable"]["post"]["responses"]


async def test_every_route_of_the_app_needs_a_token_except_the_probes() -> None:
    # Not the lists above: the app's own routes, so that a route added later is held to the rule too.
    async with running_daemon(None) as d:
        app = create_app(d.controller, access=TOKENS)
        add_metrics_route(app, Metrics().render_async)
        # What the OpenAPI document lists, and the routes it leaves out (the docs, /metrics).
        routes = [(method.upper(), path) for path, ops in app.openapi()["paths"].items() for method in ops]
        routes += [(method, route.path) for route in app.routes if isinstance(route, APIRoute)
                   for method in sorted(route.methods)]
        async with serve(app) as url, httpx.AsyncClient(base_url=url, timeout=20.0) as client:
            for method, path in routes:
                r = await client.request(method, path.replace("{name}", "favicon.png"),
                                         headers=JSON if method == "POST" else {})
                expected = 200 if path in ("/healthz", "/readyz") else 401
                assert r.status_code == expected, (method, path, r.text)
    assert len(routes) >= len(PROBES + READS + COMMANDS), routes


def test_scope_of_tells_the_tokens_apart_and_nothing_else_passes() -> None:
    assert scope_of(TOKENS, COMMAND) is TokenScope.COMMAND
    assert scope_of(TOKENS, OBSERVE) is TokenScope.OBSERVE
    for other in (None, "", COMMAND[:-1], COMMAND + "x", COMMAND.upper(), OBSERVE[1:]):
        assert scope_of(TOKENS, other) is None, other
    assert scope_of(HttpAccess(observe_token=OBSERVE), COMMAND) is None
