"""How the compiled solvers are built: at import, from one signature each, cached where numba can write."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from kinematics import _compiled

KERNELS = [_compiled.forward_solve, _compiled.inverse_closed, _compiled.inverse_newton, _compiled.inverse_batch_solve,
           _compiled.pose_buffer, _compiled.rotations_solve, _compiled.jacobians_solve, _compiled.certify_solve,
           _compiled.displaced_batch_solve]


@pytest.mark.parametrize("kernel", KERNELS, ids=lambda kernel: kernel.__name__)
def test_kernels_are_compiled_at_import_and_never_again(kernel: Any) -> None:
    # One compiled signature and compilation switched off: a call with other argument types is a TypeError
    # here rather than a compile of seconds inside a control tick.
    assert len(kernel.signatures) == 1
    arguments = [np.zeros(3, dtype=np.float32)] * len(kernel.signatures[0])
    with pytest.raises(TypeError):
        kernel(*arguments)
    assert len(kernel.signatures) == 1


def test_compile_without_a_writable_cache_falls_back_to_compiling_in_process(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[dict[str, Any]] = []

    def njit(signature: str, **options: Any) -> Callable[[Any], Any]:
        calls.append(options)
        if options.get("cache"):
            raise RuntimeError("cannot cache function 'f': no locator available for file 'f.py'")
        return lambda function: ("compiled", function)

    monkeypatch.setattr(_compiled.numba, "njit", njit)

    def f(x: float) -> float:
        return x

    assert _compiled._compile("float64(float64)")(f) == ("compiled", f)
    assert [options.get("cache", False) for options in calls] == [True, False]


def test_numba_cache_dir_is_where_the_machine_code_goes(tmp_path: Path) -> None:
    # What the systemd unit relies on: with NUMBA_CACHE_DIR set, the first process compiles into it and the next
    # one loads from it instead of compiling.
    probe = (
        "import json\n"
        "from kinematics import _compiled\n"
        "stats = _compiled.forward_solve.stats\n"
        "print(json.dumps([sum(stats.cache_hits.values()), sum(stats.cache_misses.values())]))\n"
    )
    environment = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}

    def run() -> list[int]:
        result = subprocess.run([sys.executable, "-c", probe], env=environment, capture_output=True, text=True,
                                timeout=300, check=True)
        counts: list[int] = json.loads(result.stdout.splitlines()[-1])
        return counts

    hits, misses = run()
    assert (hits, misses) == (0, 1)
    assert any((tmp_path / "cache").rglob("*forward_solve*.nbi"))
    hits, misses = run()
    assert (hits, misses) == (1, 0)
