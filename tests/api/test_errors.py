"""One error shape for every refusal, against a real uvicorn, and every status listed in the OpenAPI document."""

from __future__ import annotations

from typing import Any

import httpx
import pytest

from service.api.errors import error_body
from tests.api.conftest import Daemon

# Every error status the API answers (issue 14), and the document's shared responses that name the app-wide ones.
STATUSES = {400, 401, 403, 404, 405, 409, 413, 415, 422, 503}
SHARED = {"NotFound": 404, "MethodNotAllowed": 405, "BadRequest": 400, "ContentTooLarge": 413}


def _detail(r: httpx.Response) -> dict[str, Any]:
    body = r.json()
    assert list(body) == ["detail"] and isinstance(body["detail"], dict), body
    detail: dict[str, Any] = body["detail"]
    assert isinstance(detail.get("error"), str) and detail["error"], detail
    assert isinstance(detail.get("message"), str) and detail["message"], detail
    return detail


@pytest.mark.parametrize("path", ["/nope", "/v1/nope", "/v1/kinematics", "/v1/state/extra"])
async def test_an_unknown_path_is_404_in_the_error_shape(daemon: Daemon, path: str) -> None:
    for method in ("GET", "POST"):
        r = await daemon.client.request(method, path)
        assert r.status_code == 404, r.text
        assert _detail(r)["error"] == "not_found"


@pytest.mark.parametrize(("method", "path"), [
    ("GET", "/v1/goal"), ("DELETE", "/v1/state"), ("PUT", "/v1/enable"), ("POST", "/v1/state"),
    ("PATCH", "/v1/kinematics/forward"), ("POST", "/healthz"),
])
async def test_a_wrong_method_is_405_in_the_error_shape_with_allow(daemon: Daemon, method: str, path: str) -> None:
    r = await daemon.client.request(method, path)
    assert r.status_code == 405, r.text
    assert _detail(r)["error"] == "method_not_allowed"
    assert r.headers["allow"]


async def test_validation_keeps_its_field_list_inside_the_shape(daemon: Daemon) -> None:
    r = await daemon.client.post("/v1/goal", json={"pose": {"x": "1"}, "duraton": 2})
    assert r.status_code == 422
    detail = _detail(r)
    assert detail["error"] == "invalid_request"
    locs = {tuple(e["loc"]) for e in detail["errors"]}
    assert ("body", "pose", "x") in locs and ("body", "duraton") in locs and ("body", "pose", "y") in locs
    assert all(set(e) <= {"loc", "msg", "type", "ctx"} for e in detail["errors"]), "no echo of the input"


async def test_malformed_json_is_422_in_the_shape(daemon: Daemon) -> None:
    for body in (b"{", b"not json", b'{"pose": }', b"\xff\xfe", b""):
        r = await daemon.client.post("/v1/goal", content=body, headers={"Content-Type": "application/json"})
        assert r.status_code == 422, (body, r.text)
        assert _detail(r)["error"] == "invalid_request"


async def test_refusals_of_the_controller_keep_their_shape(daemon: Daemon) -> None:
    r = await daemon.client.post("/v1/stop")
    assert r.status_code == 409 and _detail(r)["error"] == "not_enabled"


def test_error_body_is_the_one_shape() -> None:
    assert error_body("too_large", "big", limit=3) == {"detail": {"error": "too_large", "message": "big", "limit": 3}}


def _documented(schema: dict[str, Any]) -> dict[str, set[int]]:
    return {
        f"{method.upper()} {path}": {int(s) for s in operation["responses"] if s.isdigit()}
        for path, item in schema["paths"].items()
        for method, operation in item.items()
    }


async def test_openapi_lists_every_status_each_route_can_answer(daemon: Daemon) -> None:
    schema = (await daemon.client.get("/openapi.json")).json()
    documented = _documented(schema)
    listed = set().union(*documented.values()) | {
        int(r["description"].split(":")[0]) for r in schema["components"]["responses"].values()
    }
    assert STATUSES - {401, 403} <= listed, f"not in the document: {sorted(STATUSES - listed)}"
    shared = schema["components"]["responses"]
    assert {name: int(shared[name]["description"].split(":")[0]) for name in SHARED} == SHARED
    for operation, statuses in documented.items():
        assert {400, 413} <= statuses, operation
        if operation.startswith("POST"):
            assert {415, 422} <= statuses, operation
        if operation.startswith("POST /v1/") and "kinematics" not in operation:
            assert 409 in statuses, operation
    for name in ("HTTPValidationError", "ValidationError"):
        assert name not in schema["components"]["schemas"], f"FastAPI's {name} list shape is not what we send"


async def test_openapi_declares_no_authentication_without_a_token(daemon: Daemon) -> None:
    schema = (await daemon.client.get("/openapi.json")).json()
    assert "securitySchemes" not in schema.get("components", {})
    assert all("security" not in op for item in schema["paths"].values() for op in item.values())
    assert all({401, 403}.isdisjoint(statuses) for statuses in _documented(schema).values())


async def test_openapi_lists_401_and_403_with_a_token(daemon_with_token: Daemon) -> None:
    client, token = daemon_with_token.client, daemon_with_token.token
    r = await client.get("/openapi.json", headers={"Authorization": f"Bearer {token}"})
    schema = r.json()
    documented = _documented(schema)
    guarded = {op: s for op, s in documented.items() if op not in ("GET /healthz", "GET /readyz")}
    assert guarded and all(401 in statuses for statuses in guarded.values()), guarded
    assert all(403 in s for op, s in guarded.items() if op.startswith("POST /v1/") and "kinematics" not in op)
    r = await client.post("/v1/enable")
    assert r.status_code == 401 and _detail(r)["error"] == "unauthorized"


async def test_openapi_describes_every_property(daemon: Daemon) -> None:
    schemas = (await daemon.client.get("/openapi.json")).json()["components"]["schemas"]
    bare = [(name, prop) for name, model in schemas.items() for prop, spec in model.get("properties", {}).items()
            if not spec.get("description")]
    assert schemas and not bare, f"properties without a description: {bare}"
