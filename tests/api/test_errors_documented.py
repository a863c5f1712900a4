"""docs/api.md's error table lists every error code the daemon's code can answer, with its status.

The codes are read from the source, where refusals are made (``http_error(409, "x")``, ``error_response``,
``Refusal``, ``error_body("x")``, ``"error": "x"``), so that a new refusal without its row fails here; the
codes made from tables (the controller's, the planner's) are named below.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# Made from tables or exceptions, not from a literal next to a status.
TABLED = {"not_enabled", "not_connected", "fault_latched", "superseded", "controller_error", "core_unavailable",
          "unreachable", "drive_limit", "singular", "too_fast", "invalid_goal", "fk_diverged"}
_WITH_STATUS = re.compile(r'(?:http_error|error_response|Refusal)\(\s*(\d{3}),\s*(?:\{\s*"error":\s*)?"([a-z_]+)"')
_CODE = re.compile(r'(?:"error":\s*|error_body\(\s*|_detail\(\s*)"([a-z_]+)"')
_ROW = re.compile(r"^\| (\d{3}) \| `([a-z_]+)` \|", re.MULTILINE)


def _table() -> set[tuple[int, str]]:
    text = (ROOT / "docs/api.md").read_text()
    errors = text[text.index("### Errors"):text.index("### Liveness and readiness")]
    return {(int(status), code) for status, code in _ROW.findall(errors)}


def _source() -> str:
    return "\n".join(path.read_text() for path in sorted((ROOT / "service").rglob("*.py")))


def test_every_code_in_the_source_has_its_row() -> None:
    table = _table()
    codes = {code for _, code in table}
    source = _source()
    with_status = {(int(status), code) for status, code in _WITH_STATUS.findall(source)}
    assert with_status - table == set(), "refusals whose status and code docs/api.md does not list"
    found = {code for code in _CODE.findall(source)} | TABLED
    assert found - codes == set(), "codes docs/api.md does not list"


def test_the_server_s_own_answers_are_listed() -> None:
    # Answered by the HTTP protocol and the header limit, before any route.
    assert {(400, "bad_request"), (431, "headers_too_large"), (400, "host_not_allowed"), (500, "internal")} <= _table()
