"""The REST API end to end: a real uvicorn server on 127.0.0.1, the real controller, the simulated STM32 on a pty
(the `daemon` fixtures, tests/api/conftest.py). Every request goes over a real TCP socket through httpx; waits are
bounded polls with generous deadlines, and no assertion is about how fast anything is.

Here, what stands around the routes: the token on commands and reads (not on the probes), and an unexpected
error answered 500 with the server going on.
"""

from __future__ import annotations

import pytest

from tests.api.conftest import Daemon


async def test_the_token_guards_commands_and_reads_but_not_the_probes(daemon_with_token: Daemon) -> None:
    # tests/api/test_auth.py holds every route to the two scopes; this is the single `http.token` of before.
    client = daemon_with_token.client
    auth = {"Authorization": f"Bearer {daemon_with_token.token}"}
    assert (await client.get("/healthz")).status_code == 200
    assert (await client.get("/v1/state")).status_code == 401
    for path in ("/v1/enable", "/v1/disable", "/v1/stop", "/v1/reset"):
        r = await client.post(path)
        assert r.status_code == 401, path
        assert r.headers["www-authenticate"].startswith("Bearer")
        assert r.json()["detail"]["error"] == "unauthorized"
    r = await client.post("/v1/enable", headers={"Authorization": "Bearer wrong-token"})
    assert r.status_code == 401
    assert (await client.get("/v1/state", headers=auth)).json()["mode"] == "disabled", "a refused command does nothing"
    r = await client.post("/v1/enable", headers=auth)
    assert r.status_code == 200 and r.json()["mode"] == "enabled"
    pose = (await client.get("/v1/pose", headers=auth)).json()["pose"]
    assert (await client.post("/v1/kinematics/inverse", json={"pose": pose})).status_code == 401
    assert (await client.post("/v1/kinematics/inverse", json={"pose": pose}, headers=auth)).status_code == 200


async def test_unexpected_error_is_500_and_the_server_goes_on(
    daemon: Daemon, caplog: pytest.LogCaptureFixture
) -> None:
    async def broken() -> None:
        raise RuntimeError("deliberate failure for the test")

    daemon.app.add_api_route("/test/broken", broken, methods=["GET"])
    with caplog.at_level("ERROR", logger="service.api.errors"):
        r = await daemon.client.get("/test/broken")
    assert r.status_code == 500
    assert r.json()["detail"]["error"] == "internal"
    assert any(rec.exc_info and "deliberate failure" in str(rec.exc_info[1]) for rec in caplog.records)
    assert (await daemon.client.get("/healthz")).status_code == 200
    assert (await daemon.client.post("/v1/enable")).status_code == 200
