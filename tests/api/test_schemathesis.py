"""`schemathesis run --checks all` against the daemon's real uvicorn, with and without a token: zero failures.

The CLI runs as a subprocess of the test (an asyncio one, so the server on the test's loop keeps answering), its
examples bounded (`_MAX_EXAMPLES` per operation, a fixed seed) so that a run takes seconds.
"""

from __future__ import annotations

import asyncio
import os
import shutil
import sys
from pathlib import Path

import pytest

from tests.api.conftest import Daemon

_MAX_EXAMPLES = 12
_RUN_TIMEOUT_S = 240.0  # the bound on a run that has hung, not a figure the test measures
_CONFIG = Path(__file__).with_name("schemathesis.toml")
_SCHEMATHESIS = shutil.which("schemathesis", path=str(Path(sys.executable).parent)) or shutil.which("schemathesis")


async def _run(daemon: Daemon, tmp_path: Path, *extra: str) -> tuple[int, str]:
    if _SCHEMATHESIS is None:
        pytest.fail("schemathesis is not installed: it is a test dependency (pip install -e '.[test]')")
    process = await asyncio.create_subprocess_exec(
        _SCHEMATHESIS, "--config-file", str(_CONFIG), "run", f"{daemon.url}/openapi.json",
        "--checks", "all",
        "--max-examples", str(_MAX_EXAMPLES),
        "--seed", "14",
        "--workers", "1",
        "--generation-database", "none",
        "--request-timeout", "30",
        "--no-color",
        *extra,
        cwd=tmp_path,  # whatever it writes (a report, a cache) stays out of the tree
        env={**os.environ, "SCHEMATHESIS_TELEMETRY": "false", "NO_COLOR": "1"},
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.STDOUT,
    )
    try:
        async with asyncio.timeout(_RUN_TIMEOUT_S):
            output, _ = await process.communicate()
    except TimeoutError:
        process.kill()
        await process.wait()
        pytest.fail(f"schemathesis did not finish in {_RUN_TIMEOUT_S:g} s")
    assert process.returncode is not None
    return process.returncode, output.decode(errors="replace")


async def test_schemathesis_finds_nothing_without_a_token(daemon: Daemon, tmp_path: Path) -> None:
    code, output = await _run(daemon, tmp_path)
    assert code == 0, output
    assert "No issues found" in output or "passed" in output, output


async def test_schemathesis_finds_nothing_with_a_token(daemon_with_token: Daemon, tmp_path: Path) -> None:
    token = daemon_with_token.token
    code, output = await _run(daemon_with_token, tmp_path, "--header", f"Authorization: Bearer {token}")
    assert code == 0, output
    assert "No issues found" in output or "passed" in output, output
