"""The app-wide answers in the OpenAPI document: 431 headers_too_large is listed with the size limits' body, and the
400 and 422 descriptions name every refusal the server and the strict JSON check make under those statuses."""

from __future__ import annotations

from fastapi import FastAPI

from service.api.limits import MAX_HEADER_BYTES
from service.api.routes._responses import ANSWERS, document_shared_answers


def test_431_is_a_shared_answer_with_the_limit_body() -> None:
    app = FastAPI()
    document_shared_answers(app)
    shared = app.openapi()["components"]["responses"]
    assert shared["HeadersTooLarge"] == {
        "description": f"431: Request line and headers larger than {MAX_HEADER_BYTES // 1024} KiB (headers_too_large)",
        "content": {"application/json": {"schema": {"$ref": "#/components/schemas/LimitError"}}},
    }
    assert "bad_request" in shared["BadRequest"]["description"]


def test_400_and_422_name_their_refusals() -> None:
    for code in ("host_not_allowed", "bad_request"):
        assert code in ANSWERS[400]["description"], code
    for words in ("invalid_request", "a key named twice", "byte-order mark", "too_deep", "too_many_items"):
        assert words in ANSWERS[422]["description"], words
