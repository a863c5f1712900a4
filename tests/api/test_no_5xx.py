"""Generated JSON bodies, of any shape, to every endpoint of a real uvicorn: never a 5xx, always the one error shape."""

from __future__ import annotations

import json
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.api.conftest import Daemon

POSTS = ["/v1/goal", "/v1/enable", "/v1/disable", "/v1/stop", "/v1/reset", "/v1/kinematics/inverse",
         "/v1/kinematics/forward"]
GETS = ["/v1/state", "/v1/pose", "/v1/geometry", "/healthz", "/readyz"]
AXES = ("x", "y", "z", "roll", "pitch", "yaw")

_numbers = st.one_of(
    st.integers(min_value=-(10**30), max_value=10**30),
    st.floats(allow_nan=False, allow_infinity=False),
    st.sampled_from([0, -0.0, 1e-320, 1e300, -1e308, 1.7976931348623157e308, 10_000, 10_000.0001, 360, 3600]),
)
_scalars = st.one_of(st.none(), st.booleans(), _numbers, st.text(max_size=12))
_any_json = st.recursive(
    _scalars,
    lambda children: st.lists(children, max_size=8) | st.dictionaries(st.text(max_size=8), children, max_size=8),
    max_leaves=25,
)
# Bodies near the valid ones, where the interesting refusals are: each field any JSON value, or missing.
_pose = st.fixed_dictionaries({}, optional={axis: _scalars | _any_json for axis in AXES})
_near_valid = st.one_of(
    st.fixed_dictionaries({"pose": _pose}, optional={"duration": _scalars, "relative": _scalars, "extra": _scalars}),
    st.fixed_dictionaries({"drive_angles": st.lists(_scalars, max_size=8)}, optional={"seed": _pose | _scalars}),
)
# Text that is not always JSON: NaN and Infinity literals, truncations, stray bytes.
_raw = st.one_of(
    _any_json.map(lambda v: json.dumps(v, allow_nan=True)),
    _near_valid.map(lambda v: json.dumps(v, allow_nan=True)),
    st.sampled_from(['{"pose": {"x": NaN}}', '{"pose": {"x": Infinity, "y": -Infinity}}', "{", "[", '{"a":}',
                     "\ufeff{}", '{"pose": 1e99999}', '"\\ud800"']),
    st.text(max_size=40),
).map(lambda text: text.encode("utf-8", errors="surrogatepass"))


def _check(method: str, path: str, status: int, body: Any) -> None:
    assert status < 500, (method, path, status, body)
    if status >= 400:
        assert isinstance(body, dict) and list(body) == ["detail"], (method, path, body)
        assert isinstance(body["detail"].get("error"), str), (method, path, body)


@settings(max_examples=150, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(path=st.sampled_from(POSTS + GETS), body=_raw, as_json=st.booleans())
async def test_no_body_of_any_shape_gets_a_5xx(daemon: Daemon, path: str, body: bytes, as_json: bool) -> None:
    method = "GET" if path in GETS else "POST"
    headers = {"Content-Type": "application/json" if as_json else "text/plain"}
    r = await daemon.client.request(method, path, content=body, headers=headers)
    _check(method, path, r.status_code, r.json())
