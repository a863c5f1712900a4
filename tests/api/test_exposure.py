"""What a browser on the lab network can and cannot make the API do: the Host allow-list, JSON-only bodies, CORS.

Against a real uvicorn around the real controller on the simulator. The client connects to 127.0.0.1 and
sends whatever Host and Origin headers a browser lured to another name or site would.
"""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator

import httpx
import pytest

from service.access import HttpAccess, resolve_access
from service.api import create_app
from service.api.security import host_allowed
from service.config import DaemonConfig
from tests.api.conftest import running_daemon
from tests.api.server import serve

JSON = {"Content-Type": "application/json"}
LAB = "https://dashboard.lab.example"


@contextlib.asynccontextmanager
async def api_with(access: HttpAccess) -> AsyncIterator[httpx.AsyncClient]:
    async with (
        running_daemon(None) as d,
        serve(create_app(d.controller, access=access)) as url,
        httpx.AsyncClient(base_url=url, timeout=20.0) as client,
    ):
        yield client


def access(**http: object) -> HttpAccess:
    """The access `hexapod serve` would run with for this `[http]` section."""
    return resolve_access(DaemonConfig.model_validate({"http": http}).http, environ={})


async def test_a_foreign_host_header_is_refused_before_anything_else() -> None:
    async with api_with(access(allowed_hosts=["hexapod-1.lab.example", "*.robots.example"])) as client:
        for host in ("127.0.0.1", "127.0.0.1:8000", "localhost:8000", "[::1]:8000", "HEXAPOD-1.lab.example",
                     "hexapod-1.lab.example.:80", "arm.robots.example"):
            r = await client.get("/healthz", headers={"Host": host})
            assert r.status_code == 200, (host, r.text)
        for host in ("attacker.example", "attacker.example:8000", "robots.example", "hexapod-1.lab.example.evil",
                     "127.0.0.1.nip.io", "[::2]:8000"):
            for method, path in (("GET", "/v1/state"), ("POST", "/v1/enable"), ("GET", "/no/such/route")):
                r = await client.request(method, path, headers={"Host": host, **JSON})
                assert r.status_code == 400, (host, path, r.text)
                detail = r.json()["detail"]
                assert detail["error"] == "host_not_allowed", detail
                assert "http.allowed_hosts" in detail["message"] and host in detail["message"], detail
        state = (await client.get("/v1/state")).json()
        assert state["mode"] == "disabled", "the refused enables did not reach the controller"


async def test_the_bind_name_is_allowed_and_a_star_allows_any() -> None:
    named = access(host="hexapod-1.lab.example", token="Xq3vT9-kLm2pR8wZ_c4bN7yH1jF6dS0a")
    assert "hexapod-1.lab.example" in named.allowed_hosts
    async with api_with(access(allowed_hosts=["*"])) as client:
        assert (await client.get("/healthz", headers={"Host": "anything.example"})).status_code == 200


@pytest.mark.parametrize(
    ("header", "allowed"),
    [("localhost", True), ("LocalHost:80", True), ("[::1]", True), ("::1", True), ("", False), (":8000", False),
     ("localhost.evil", False), ("evil-localhost", False)],
)
def test_host_header_parsing(header: str, allowed: bool) -> None:
    assert host_allowed(header, ("localhost", "127.0.0.1", "::1")) is allowed


async def test_posts_need_a_json_content_type() -> None:
    async with api_with(access()) as client:
        for content_type in ("text/plain", "application/x-www-form-urlencoded", "multipart/form-data; boundary=x",
                             "application/jsonx", "text/json"):
            r = await client.post("/v1/enable", content=b"{}", headers={"Content-Type": content_type})
            assert r.status_code == 415, (content_type, r.text)
            assert r.json()["detail"]["error"] == "unsupported_media_type"
            assert "application/json" in r.json()["detail"]["message"]
        # A body with no content type at all is refused too: it is what a cross-site "simple" POST sends.
        r = await client.post("/v1/goal", content=b'{"pose": {}}', headers={"Content-Type": ""})
        assert r.status_code == 415, r.text
        assert (await client.get("/v1/state")).json()["mode"] == "disabled", "no refused POST enabled the drives"
        # JSON, with or without parameters, goes on to the route.
        for content_type in ("application/json", "Application/JSON; charset=utf-8"):
            r = await client.post("/v1/disable", content=b"", headers={"Content-Type": content_type})
            assert r.status_code == 200, (content_type, r.text)


async def test_a_bodiless_post_needs_json_only_when_a_browser_sends_it_from_another_site() -> None:
    async with api_with(access(cors_origins=[LAB])) as client:
        # curl -XPOST and the CLI send no Content-Type and no Origin.
        assert (await client.post("/v1/disable")).status_code == 200
        r = await client.post("/v1/enable", headers={"Origin": "https://attacker.example"})
        assert r.status_code == 415, r.text
        assert "https://attacker.example" in r.json()["detail"]["message"]
        assert (await client.get("/v1/state")).json()["mode"] == "disabled"
        # An origin the configuration allows is a page the operator trusts.
        assert (await client.post("/v1/disable", headers={"Origin": LAB})).status_code == 200


async def test_cors_is_off_unless_origins_are_configured() -> None:
    preflight = {"Origin": LAB, "Access-Control-Request-Method": "POST",
                 "Access-Control-Request-Headers": "authorization, content-type"}
    async with api_with(access()) as client:
        r = await client.get("/v1/state", headers={"Origin": LAB})
        assert r.status_code == 200 and "access-control-allow-origin" not in r.headers
        r = await client.options("/v1/enable", headers=preflight)
        assert "access-control-allow-origin" not in r.headers, r.headers
        assert r.status_code == 405, r.text  # no CORS: OPTIONS is just a method the route does not have
    async with api_with(access(cors_origins=[LAB])) as client:
        r = await client.options("/v1/enable", headers=preflight)
        assert r.status_code == 200, r.text
        assert r.headers["access-control-allow-origin"] == LAB
        assert "POST" in r.headers["access-control-allow-methods"]
        assert "authorization" in r.headers["access-control-allow-headers"].lower()
        assert "access-control-allow-credentials" not in r.headers
        r = await client.get("/v1/state", headers={"Origin": LAB})
        assert r.headers["access-control-allow-origin"] == LAB
        # Another site's page is not let in by the configured one.
        r = await client.options("/v1/enable", headers=preflight | {"Origin": "https://attacker.example"})
        assert "access-control-allow-origin" not in r.headers
        r = await client.get("/v1/state", headers={"Origin": "https://attacker.example"})
        assert "access-control-allow-origin" not in r.headers


async def test_allow_unauthenticated_shows_its_warning_in_the_state() -> None:
    exposed = access(host="0.0.0.0", allow_unauthenticated=True)
    async with api_with(exposed) as client:
        state = (await client.get("/v1/state")).json()
    assert state["warnings"] == list(exposed.warnings)
    assert "http.allow_unauthenticated = true" in state["warnings"][0]
    async with api_with(access()) as client:
        assert (await client.get("/v1/state")).json()["warnings"] == []
