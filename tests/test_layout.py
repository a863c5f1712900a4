"""The architecture's import rules, read from the source: protocol/ and kinematics/ do no I/O."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FORBIDDEN = {
    "protocol": {"asyncio", "serial", "serial_asyncio", "serial_asyncio_fast", "socket", "threading", "time",
                 "selectors", "service", "zenoh", "fastapi"},
    "kinematics": {"asyncio", "serial", "socket", "threading", "service", "protocol", "zenoh", "fastapi"},
}


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_imports_no_io(package: str) -> None:
    files = sorted((ROOT / package).rglob("*.py"))
    assert files, f"{package}/ has no modules"
    for path in files:
        bad = imported_modules(path) & FORBIDDEN[package]
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_the_command_line_starts_without_the_compiled_kinematics() -> None:
    """`hexapod state`, `move`, `watch` ... talk to a daemon: they must not pay the ~0.7 s of loading numba's
    kernels (and the daemon's modules) before doing anything."""
    import subprocess
    import sys

    probe = "import sys, service.cli; print(sorted(m for m in ('kinematics', 'numba', 'fastapi') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
