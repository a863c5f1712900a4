"""numba and scipy load at the first solve or conversion, not with the package (`kinematics._kernels`)."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

import kinematics._forward
import kinematics._pose
from kinematics import Geometry, Pose, _compiled

_HEAVY = ("numba", "llvmlite", "scipy")


def _run(script: str) -> dict[str, object]:
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
                            check=True)
    loaded: dict[str, object] = json.loads(result.stdout.splitlines()[-1])
    return loaded


def test_poses_and_a_pickled_geometry_need_neither_numba_nor_scipy(tmp_path: Path) -> None:
    # What the REST API's process does: unpickle the daemon's geometry, build poses from requests, read them.
    pickled = tmp_path / "geometry.pickle"
    pickled.write_bytes(pickle.dumps((Geometry.default(), Pose.from_xyzrpy(0.01, 0.0, 0.15, 0.1, 0.0, 0.2))))
    script = (
        "import json, pickle, sys\n"
        "from kinematics import Pose\n"
        f"geometry, pose = pickle.loads(open({str(pickled)!r}, 'rb').read())\n"
        "built = Pose.from_xyzrpy(0.01, 0.0, 0.15, 0.1, 0.0, 0.2)\n"
        "same = built == pose and bool((built.rotation == pose.rotation).all())\n"
        "mapping = geometry.to_mapping(); home = geometry.home.xyzrpy().tolist()\n"
        f"before = [m for m in {_HEAVY!r} if m in sys.modules]\n"
        "from kinematics import forward\n"
        "forward(geometry, [0.0] * 6, geometry.home)\n"
        "import kinematics._forward as f\n"
        f"after = [m for m in {_HEAVY[:2]!r} if m in sys.modules]\n"
        "print(json.dumps({'before': before, 'after': after, 'same': same,\n"
        "                  'bound': type(f.forward_solve).__name__}))\n"
    )
    loaded = _run(script)
    assert loaded["before"] == []
    assert loaded["same"] is True  # the plain-Python pose buffer gives the compiled kernel's bits
    # The first solve loads the kernels and puts them in place of the stand-ins, as the module's globals.
    assert loaded["after"] == ["numba", "llvmlite"] and loaded["bound"] == "CPUDispatcher"


def test_in_a_process_that_solved_the_modules_call_the_kernels_themselves() -> None:
    Geometry.default()  # solves its home pose
    assert kinematics._forward.forward_solve is _compiled.forward_solve
    assert kinematics._pose.pose_buffer is _compiled.pose_buffer


@given(st.lists(st.floats(-4.0, 4.0), min_size=6, max_size=6))
def test_the_python_pose_buffer_is_the_compiled_one_bit_for_bit(values: list[float]) -> None:
    python, compiled = np.empty(15), np.empty(15)
    kinematics._pose._pose_buffer_python(*values, python)
    _compiled.pose_buffer(*values, compiled)
    assert python.tobytes() == compiled.tobytes()
