"""deploy/hexapod.toml: the daemon accepts it, and it keeps naming every option of the configuration schema."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from service.config import DaemonConfig, load_config

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
CONFIG = DEPLOY / "hexapod.toml"


def schema_keys(model: type[BaseModel], prefix: str = "") -> set[str]:
    keys = set()
    for name, info in model.model_fields.items():
        annotation = info.annotation
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            keys |= schema_keys(annotation, f"{prefix}{name}.")
        else:
            keys.add(prefix + name)
    return keys


def file_keys(data: dict[str, Any], prefix: str = "") -> set[str]:
    keys = set()
    for name, value in data.items():
        keys |= file_keys(value, f"{prefix}{name}.") if isinstance(value, dict) else {prefix + name}
    return keys


def test_check_config_accepts_it() -> None:
    exe = Path(sys.executable).with_name("hexapod")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "service.cli"]
    result = subprocess.run([*cmd, "check-config", str(CONFIG)], capture_output=True, text=True, timeout=60,
                            check=False)
    assert result.returncode == 0, result.stderr
    assert "ok (robot 'default', link /dev/hexapod-mcu" in result.stdout


def test_every_option_of_the_schema_is_in_the_file() -> None:
    in_file = file_keys(tomllib.loads(CONFIG.read_text()))
    in_schema = schema_keys(DaemonConfig)
    assert in_schema - in_file == set(), "options missing from deploy/hexapod.toml"
    assert in_file - in_schema == set(), "options in deploy/hexapod.toml the daemon does not know"


def test_every_option_is_commented() -> None:
    lines = CONFIG.read_text().splitlines()
    for i, line in enumerate(lines):
        if "=" in line and not line.lstrip().startswith("#"):
            commented = "#" in line.split("=", 1)[1] or (i > 0 and lines[i - 1].lstrip().startswith("#"))
            assert commented, f"line {i + 1} has no comment: {line!r}"


def test_it_is_a_production_configuration() -> None:
    cfg = load_config(CONFIG)
    assert cfg.link.url == "/dev/hexapod-mcu"  # the udev rule's name
    assert cfg.link.codec == "binary"
    assert cfg.zenoh.connect, "no Zenoh router to connect to"
    assert cfg.zenoh.multicast_scouting is False
    assert cfg.zenoh.mode == "peer"  # a client could not start while the router is down
    # Serving beyond loopback needs tokens: each scope's a systemd credential the unit loads from a file
    # install.sh writes, and no secret in the file itself.
    assert cfg.http.host not in ("127.0.0.1", "::1", "localhost")
    assert not cfg.http.allow_unauthenticated
    unit = (DEPLOY / "hexapod.service").read_text()
    script = (DEPLOY / "install.sh").read_text()
    for name, scope in ((cfg.http.token_credential, "command"), (cfg.http.observe_token_credential, "observe")):
        assert f"LoadCredential={name}:/etc/hexapod/{scope}.token\n" in unit
    assert 'token_file="$P$CONFDIR/$scope.token"' in script and "for scope in command observe" in script
    assert (cfg.http.token, cfg.http.observe_token) == ("", "")
    assert "CHANGE-ME" not in CONFIG.read_text()


def test_the_unit_reads_the_file_install_sh_writes() -> None:
    unit = (DEPLOY / "hexapod.service").read_text()
    script = (DEPLOY / "install.sh").read_text()
    assert "--config /etc/hexapod/hexapod.toml" in unit
    assert 'CONFDIR=/etc/hexapod\nCONF="$CONFDIR/hexapod.toml"' in script
