"""What the HTTP process holds: however it is used, it maps neither numba nor numpy nor scipy (its RSS and PSS are
recorded as test properties; the figure is in docs/deploy.md).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.api.conftest import AUTH, Remote
from tests.api.remote_process import HOME


def _memory_mb(pid: int) -> tuple[float, float]:
    """(RSS, PSS) of process ``pid`` in MiB: PSS shares each shared page among the processes mapping it."""
    fields = {}
    for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines()[1:]:
        key, value, *_ = line.split()
        fields[key.rstrip(":")] = int(value) / 1024
    return fields["Rss"], fields["Pss"]


def _mapped(pid: int, *names: str) -> list[str]:
    return sorted({line.split()[-1] for line in Path(f"/proc/{pid}/maps").read_text().splitlines()
                   if any(name in line for name in names)})


async def test_the_http_process_maps_no_numba_numpy_or_scipy_however_it_is_used(
    remote: Remote, record_property: pytest.RecordProperty
) -> None:
    client, pid = remote.client, remote.http.pid
    assert pid is not None
    # Everything that handled poses and solutions in the HTTP process: kinematics both ways and a refusal,
    # a goal and its refusals, the state with its poses, the measured pose, the geometry with its home pose.
    inverse = (await client.post("/v1/kinematics/inverse", json={"pose": {**HOME, "roll": 3.0}})).json()
    assert (await client.post("/v1/kinematics/forward", json={"drive_angles": inverse["drive_angles"]})).is_success
    assert (await client.post("/v1/kinematics/inverse", json={"pose": {**HOME, "z": 400.0}})).status_code == 422
    assert (await client.post("/v1/enable", headers=AUTH)).is_success
    assert (await client.post("/v1/goal", json={"pose": {**HOME, "x": 500.0}}, headers=AUTH)).status_code == 422
    too_fast = {"pose": {**HOME, "x": 20.0}, "duration": 0.01}
    assert (await client.post("/v1/goal", json=too_fast, headers=AUTH)).status_code == 422
    assert (await client.post("/v1/goal", json={"pose": {**HOME, "x": 3.0}}, headers=AUTH)).status_code == 202
    assert (await client.get("/v1/state")).json()["goal"] is not None
    assert (await client.get("/v1/pose")).is_success and (await client.get("/readyz")).is_success
    assert (await client.get("/v1/geometry")).is_success
    assert (await client.post("/v1/disable", headers=AUTH)).is_success
    assert (await client.get("/metrics")).is_success

    # The check can see them: this process, the daemon's side, maps them all.
    compiled = ("numba", "llvmlite", "_multiarray_umath", "scipy")
    assert all(_mapped(os.getpid(), name) for name in compiled)
    assert _mapped(pid, *compiled) == []
    rss, pss = _memory_mb(pid)
    record_property("http_process_rss_mb", round(rss, 1))
    record_property("http_process_pss_mb", round(pss, 1))
    print(f"HTTP process {pid}: RSS {rss:.1f} MiB, PSS {pss:.1f} MiB")  # for -rP; the figure is in docs/deploy.md
