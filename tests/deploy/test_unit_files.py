"""The systemd unit and the udev rule, checked by systemd's and udev's own parsers."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
UNIT = DEPLOY / "hexapod.service"
RULE = DEPLOY / "99-hexapod.rules"
INSTALLED_EXEC = "/opt/hexapod/venv/bin/hexapod"

needs_systemd_analyze = pytest.mark.skipif(
    shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed (apt-get install systemd)"
)


def unit_for_verify(tmp_path: Path) -> Path:
    """A copy of the unit whose ExecStart names an executable that exists here.

    `systemd-analyze verify` fails a unit whose ExecStart binary is missing, and /opt/hexapod/venv is only
    there after install.sh has run. The test venv's own `hexapod` console script is the same entry point,
    so only the path differs from the shipped unit; the test checks that nothing else was changed.
    """
    exe = Path(sys.executable).parent / "hexapod"
    if not exe.exists():
        pytest.skip(f"{exe} missing: the project is not installed into the test venv")
    text = UNIT.read_text()
    assert text.count(INSTALLED_EXEC) == 1
    copy = tmp_path / "hexapod.service"
    copy.write_text(text.replace(INSTALLED_EXEC, str(exe)))
    return copy


def directives(text: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for line in text.splitlines():
        if line and not line.startswith(("#", "[")):
            key, _, val = line.partition("=")
            out.setdefault(key, []).append(val)
    return out


@needs_systemd_analyze
def test_systemd_analyze_verify_is_clean(tmp_path: Path) -> None:
    copy = unit_for_verify(tmp_path)
    result = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", str(copy)], capture_output=True, text=True, timeout=60,
    )
    # verify exits 0 even for an unknown key ("ignoring"), so any line about our file is a failure too.
    ours = [line for line in (result.stdout + result.stderr).splitlines() if str(copy) in line]
    assert result.returncode == 0, result.stderr
    assert ours == []


@needs_systemd_analyze
def test_security_exposure_stays_low(tmp_path: Path) -> None:
    copy = unit_for_verify(tmp_path)
    result = subprocess.run(
        ["systemd-analyze", "security", "--offline=yes", "--threshold=20", str(copy)],
        capture_output=True, text=True, timeout=60,
    )
    if "--offline" in result.stderr and "unrecognized" in result.stderr:
        pytest.skip("this systemd-analyze has no --offline (needs systemd >= 250)")
    match = re.search(r"Overall exposure level for hexapod\.service: (\d+\.\d+)", result.stdout)
    assert match, result.stdout + result.stderr
    # The threshold is on systemd's 0..100 scale: 20 = an exposure of 2.0 ("OK"); 1.5 when this was written.
    assert float(match.group(1)) <= 2.0
    assert result.returncode == 0


def test_unit_has_what_the_issue_asks_for() -> None:
    d = directives(UNIT.read_text())
    assert d["Type"] == ["notify"]
    assert d["WatchdogSec"] == ["2"]
    assert d["Restart"] == ["on-failure"]
    assert d["KillSignal"] == ["SIGTERM"]
    assert d["ExecStart"] == [f"{INSTALLED_EXEC} serve --config /etc/hexapod/hexapod.toml"]
    assert d["ProtectSystem"] == ["strict"]
    assert d["NoNewPrivileges"] == ["yes"]
    assert d["DevicePolicy"] == ["closed"]
    assert {"/dev/hexapod-mcu rw", "char-ttyACM rw", "char-ttyUSB rw"} <= set(d["DeviceAllow"])
    assert d["SupplementaryGroups"] == ["dialout"]
    assert d["StateDirectory"] == ["hexapod"]
    assert "TimeoutStopSec" in d
    assert "PrivateDevices" not in d  # it would hide the serial port


def test_every_unit_setting_is_explained() -> None:
    # A setting may share a comment with the lines right after it, but not across a blank line or a section.
    commented = False
    for number, line in enumerate(UNIT.read_text().splitlines(), 1):
        if not line.strip() or line.startswith("["):
            commented = False
        elif line.startswith("#"):
            commented = True
        else:
            assert commented, f"hexapod.service:{number} {line!r} has no comment saying why"


def run_udev_parser(rules_dir: Path) -> str:
    """Run the real udev rules parser on `rules_dir` without touching the machine's /etc.

    udevadm reads rules only from fixed system directories, so the test bind-mounts its own directory over
    /etc/udev/rules.d inside a private mount namespace (`unshare -m`), visible to that one command only.
    """
    if shutil.which("udevadm") is None or shutil.which("unshare") is None:
        pytest.skip("udevadm or unshare missing (apt-get install udev util-linux)")
    if os.geteuid() != 0:
        pytest.skip("a private mount namespace needs root")
    if not Path("/sys/class/tty/tty0").exists():
        pytest.skip("no /sys/class/tty/tty0 to run udevadm test against")
    script = 'mount --bind "$1" /etc/udev/rules.d && exec udevadm test /sys/class/tty/tty0'
    result = subprocess.run(
        ["unshare", "-m", "sh", "-c", script, "sh", str(rules_dir)], capture_output=True, text=True, timeout=60,
    )
    if "unshare failed" in result.stderr or "mount:" in result.stderr:
        pytest.skip(f"cannot make a private mount namespace here: {result.stderr.strip()[:200]}")
    return result.stdout + result.stderr


def test_udev_rule_parses_without_errors(tmp_path: Path) -> None:
    # `udevadm verify` only exists from systemd 253; `udevadm test` runs the same parser and names any bad
    # line as "<file>:<line> <problem>".
    shutil.copy(RULE, tmp_path / RULE.name)
    # A known-bad rule beside ours proves the parser's complaints reach this test.
    (tmp_path / "98-bad.rules").write_text('SUBSYSTEM=="tty", NOSUCHKEY=="1", SYMLINK+="x"\n')
    output = run_udev_parser(tmp_path)
    assert f"Reading rules file: /etc/udev/rules.d/{RULE.name}" in output
    assert "/etc/udev/rules.d/98-bad.rules:1" in output
    complaints = [line for line in output.splitlines() if line.startswith(f"/etc/udev/rules.d/{RULE.name}:")]
    assert complaints == []


def test_udev_rule_matches_the_documented_adapter() -> None:
    rules = [line for line in RULE.read_text().splitlines() if line and not line.startswith("#")]
    assert len(rules) == 1
    rule = rules[0]
    for part in ('SUBSYSTEM=="tty"', 'ATTRS{idVendor}=="0483"', 'ATTRS{idProduct}=="5740"', "ATTRS{serial}==",
                 'SYMLINK+="hexapod-mcu"', 'GROUP="dialout"'):
        assert part in rule
    assert "udevadm info" in RULE.read_text()


_MDWE_PROBE = """
import ctypes, sys
libc = ctypes.CDLL(None, use_errno=True)
PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN = 65, 1  # what systemd uses for MemoryDenyWriteExecute=yes (Linux >= 6.3)
if libc.prctl(PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN, 0, 0, 0) != 0:
    sys.exit(77)
from kinematics import Geometry, forward, inverse
g = Geometry.default()
forward(g, inverse(g, g.home).drive_angles, seed=g.home)
"""


def test_the_unit_lets_the_compiled_kinematics_run() -> None:
    """MemoryDenyWriteExecute=yes stops numba from mapping its machine code: the daemon would not start.

    The probe applies what systemd applies for that setting and imports the kinematics. If it ever passes
    (numba no longer needs executable memory), the unit can deny it again, and this test says so.
    """
    probe = subprocess.run([sys.executable, "-c", _MDWE_PROBE], capture_output=True, text=True, timeout=120,
                           cwd=DEPLOY.parent)
    if probe.returncode == 77:
        pytest.skip("this kernel has no PR_SET_MDWE (Linux < 6.3)")
    assert probe.returncode != 0 and "executable memory" in probe.stderr, (
        "the kinematics ran with write-xor-execute memory enforced: MemoryDenyWriteExecute=yes is possible again"
    )
    assert directives(UNIT.read_text()).get("MemoryDenyWriteExecute", ["no"]) != ["yes"]
