"""deploy/install.sh into a staging root: install, reinstall, uninstall, purge; never the real /opt or /etc.

The script runs from a copy of the checkout (without .venv, .git and caches), so pip's in-tree build leaves
nothing in the shared working tree. PIP_NO_DEPS=1 keeps the test to the project itself: resolving numpy,
scipy and Zenoh into a fresh venv would only test pip. Fake systemctl/udevadm/useradd/chgrp on PATH record
any call, because a staging install must make none of them.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from service.access import resolve_access
from service.config import load_config

REPO = Path(__file__).resolve().parents[2]
SYSTEM_TOOLS = ("systemctl", "udevadm", "useradd", "userdel", "chgrp")

pytestmark = pytest.mark.timeout(600)  # two venv builds and pip installs on a loaded machine


@pytest.fixture(scope="module")
def checkout(tmp_path_factory: pytest.TempPathFactory) -> Path:
    src = tmp_path_factory.mktemp("checkout") / "hexapod"
    shutil.copytree(
        REPO, src,
        ignore=shutil.ignore_patterns(".venv", ".git", "*cache*", ".hypothesis", "build", "*.egg-info",
                                      "__pycache__", "results"),
    )
    return src


@pytest.fixture
def tools(tmp_path: Path) -> tuple[Path, Path]:
    bindir, log = tmp_path / "fakebin", tmp_path / "calls.log"
    bindir.mkdir()
    for name in SYSTEM_TOOLS:
        tool = bindir / name
        tool.write_text(f'#!/bin/sh\necho "{name} $*" >> "{log}"\n')
        tool.chmod(0o755)
    return bindir, log


def run(checkout: Path, tools: tuple[Path, Path], *args: str, **env: str) -> subprocess.CompletedProcess[str]:
    bindir, _ = tools
    environ = {k: v for k, v in os.environ.items() if k != "DESTDIR"}
    environ.update(PATH=f"{bindir}:{environ['PATH']}", PIP_NO_DEPS="1", **env)
    return subprocess.run(
        ["bash", str(checkout / "deploy" / "install.sh"), *args],
        capture_output=True, text=True, timeout=540, env=environ, check=False,
    )


def tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*") if "opt/hexapod/venv/" not in str(p)}


def test_install_reinstall_uninstall_purge(checkout: Path, tools: tuple[Path, Path], tmp_path: Path) -> None:
    root = tmp_path / "root"
    _, calls = tools

    first = run(checkout, tools, "--root", str(root))
    assert first.returncode == 0, first.stderr
    venv_python = root / "opt/hexapod/venv/bin/python"
    assert (root / "opt/hexapod/venv/bin/hexapod").exists()
    shown = subprocess.run([str(venv_python), "-m", "pip", "show", "-f", "hexapod"],
                           capture_output=True, text=True, timeout=120, check=True).stdout
    assert "Version: 0.1.0" in shown
    assert "service/sdnotify.py" in shown  # the real package, not an editable pointer back to the checkout
    unit = root / "etc/systemd/system/hexapod.service"
    assert unit.read_text() == (checkout / "deploy/hexapod.service").read_text()
    assert (root / "etc/udev/rules.d/99-hexapod.rules").read_text() == (
        checkout / "deploy/99-hexapod.rules").read_text()
    config = root / "etc/hexapod/hexapod.toml"
    assert config.read_text() == (checkout / "deploy/hexapod.toml").read_text()
    assert config.stat().st_mode & 0o777 == 0o640
    # One fresh random token per scope, in the root-only files the unit's LoadCredential= lines name.
    tokens = {scope: root / f"etc/hexapod/{scope}.token" for scope in ("command", "observe")}
    values = {scope: path.read_text() for scope, path in tokens.items()}
    for scope, path in tokens.items():
        assert re.fullmatch(r"[A-Za-z0-9_-]{43}\n", values[scope]), values[scope]
        assert path.stat().st_mode & 0o777 == 0o600
        assert f"a new {scope} token" in first.stdout
    assert values["command"] != values["observe"]
    check = subprocess.run([str(Path(sys.executable).with_name("hexapod")), "check-config", str(config)],
                           capture_output=True, text=True, timeout=60, check=False)
    assert check.returncode == 0, check.stderr
    # As the unit runs it: the credentials are the token files, and serve's checks accept them.
    env = {"CREDENTIALS_DIRECTORY": str(tmp_path / "credentials")}
    (tmp_path / "credentials").mkdir()
    for scope, name in (("command", "command-token"), ("observe", "observe-token")):
        (tmp_path / "credentials" / name).write_text(values[scope])
    access = resolve_access(load_config(config).http, environ=env)
    assert (access.command_token, access.observe_token) == (values["command"].strip(), values["observe"].strip())
    assert not calls.exists(), calls.read_text()

    # The operator edits the config; an upgrade must keep it, reuse the venv and end with the same tree.
    config.write_text('robot = "left-arm"\n')
    rule = root / "etc/udev/rules.d/99-hexapod.rules"
    site_rule = rule.read_text().replace("205F35A54E4B", "0012ABCDEF00")  # this site's adapter serial
    rule.write_text(site_rule)
    before = tree(root)
    cfg = root / "opt/hexapod/venv/pyvenv.cfg"
    venv_id = cfg.stat().st_ino, cfg.stat().st_mtime_ns  # recreating the venv would change both
    second = run(checkout, tools, "--root", str(root))
    assert second.returncode == 0, second.stderr
    assert config.read_text() == 'robot = "left-arm"\n'
    assert rule.read_text() == site_rule
    assert "keeping existing" in second.stdout
    assert "99-hexapod.rules (the new default" in second.stdout
    assert tree(root) == before
    assert (cfg.stat().st_ino, cfg.stat().st_mtime_ns) == venv_id

    # What systemd creates for a running service: its state and the cache of compiled kinematics.
    (root / "var/lib/hexapod").mkdir(parents=True)
    (root / "var/cache/hexapod/numba").mkdir(parents=True)
    (root / "var/cache/hexapod/numba/forward_solve.nbi").write_bytes(b"machine code")
    gone = run(checkout, tools, "--uninstall", "--root", str(root))
    assert gone.returncode == 0, gone.stderr
    assert tree(root) == {"etc", "etc/hexapod", "etc/hexapod/hexapod.toml", "etc/hexapod/command.token",
                          "etc/hexapod/observe.token", "var", "var/lib", "var/lib/hexapod"}
    assert config.read_text() == 'robot = "left-arm"\n'
    assert {scope: path.read_text() for scope, path in tokens.items()} == values, "an upgrade keeps the tokens"

    again = run(checkout, tools, "--uninstall", "--root", str(root))  # uninstalling twice is fine too
    assert again.returncode == 0, again.stderr

    purged = run(checkout, tools, "--uninstall", "--purge", "--root", str(root))
    assert purged.returncode == 0, purged.stderr
    assert tree(root) == set()
    assert not calls.exists(), calls.read_text()


def test_destdir_is_the_same_as_root(checkout: Path, tools: tuple[Path, Path], tmp_path: Path) -> None:
    # Uninstall needs no venv build, so this checks DESTDIR cheaply: it must act on the staging root.
    root = tmp_path / "dest"
    (root / "etc/hexapod").mkdir(parents=True)
    (root / "etc/hexapod/hexapod.toml").write_text("kept\n")
    (root / "etc/systemd/system").mkdir(parents=True)
    (root / "etc/systemd/system/hexapod.service").write_text("old\n")
    result = run(checkout, tools, "--uninstall", DESTDIR=str(root))
    assert result.returncode == 0, result.stderr
    assert tree(root) == {"etc", "etc/hexapod", "etc/hexapod/hexapod.toml"}


@pytest.mark.parametrize(
    ("args", "message"),
    [(["--bogus"], "unknown argument '--bogus'"), (["--purge"], "--purge only makes sense"), (["--root"], "needs")],
)
def test_bad_arguments_are_refused(
    checkout: Path, tools: tuple[Path, Path], args: list[str], message: str
) -> None:
    result = run(checkout, tools, *args)
    assert result.returncode == 2
    assert message in result.stderr


def test_missing_source_file_is_named(checkout: Path, tools: tuple[Path, Path], tmp_path: Path) -> None:
    broken = tmp_path / "broken"
    shutil.copytree(checkout / "deploy", broken / "deploy")
    (broken / "deploy" / "99-hexapod.rules").unlink()
    result = subprocess.run(["bash", str(broken / "deploy" / "install.sh"), "--root", str(tmp_path / "r")],
                            capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 1
    assert "99-hexapod.rules is missing" in result.stderr


def test_shellcheck_clean() -> None:
    if shutil.which("shellcheck") is None:
        pytest.skip("shellcheck not installed (apt-get install shellcheck)")
    result = subprocess.run(["shellcheck", str(REPO / "deploy" / "install.sh")], capture_output=True, text=True,
                            timeout=60, check=False)
    assert result.returncode == 0, result.stdout
