"""A token file that other users may read, or others or its group may change, is a warning naming the file, its
mode and the fix: logged at every start and listed in GET /v1/state's `warnings`, through the real `hexapod serve`.

Group read is no warning (the shipped layout lets the service's group read root's files: root:hexapod 0640), nor
is a systemd credential, which systemd keeps private to the service.
"""

from __future__ import annotations

import secrets
import signal
from collections.abc import Callable
from pathlib import Path

import pytest

from service.access import resolve_access
from service.config import DaemonConfig
from tests.deploy import test_serve
from tests.deploy.test_serve import Served
from tests.deploy.test_serve_auth import bearer, write_config

start = test_serve.serve  # the `serve` fixture, as `start`

COMMAND = secrets.token_urlsafe(32)
OBSERVE = secrets.token_urlsafe(32)


def _warnings(tmp_path: Path, mode: int, key: str = "token_file") -> tuple[str, ...]:
    path = tmp_path / "scope.token"
    path.write_text(COMMAND + "\n")
    path.chmod(mode)
    http = DaemonConfig.model_validate({"http": {key: str(path)}}).http
    access = resolve_access(http, environ={})
    assert (access.command_token or access.observe_token) == COMMAND
    return access.warnings


@pytest.mark.parametrize(("mode", "says"), [
    (0o644, "every user of this machine can read it"),
    (0o604, "every user of this machine can read it"),
    (0o666, "every user of this machine can read it and every user can change it"),
    (0o602, "every user can change it"),
    (0o660, "its group can change it"),
    (0o620, "its group can change it"),
])
def test_a_token_file_others_may_read_or_change_is_a_warning(tmp_path: Path, mode: int, says: str) -> None:
    path = tmp_path / "scope.token"
    for key in ("token_file", "observe_token_file"):
        (warning,) = _warnings(tmp_path, mode, key)
        assert warning == (f"http.{key} ({path}): the token file has mode {mode:04o}, so {says}: chmod 600 {path} "
                           "(or 640, if its group must read it)")


@pytest.mark.parametrize("mode", [0o600, 0o400, 0o640, 0o440, 0o700, 0o750, 0o601])
def test_a_token_file_only_its_owner_and_group_read_is_no_warning(tmp_path: Path, mode: int) -> None:
    assert _warnings(tmp_path, mode) == ()


def test_a_credential_is_not_checked(tmp_path: Path) -> None:
    # systemd makes the credentials' directory private to the service, whatever the files' modes say.
    (tmp_path / "command-token").write_text(COMMAND)
    (tmp_path / "command-token").chmod(0o644)
    http = DaemonConfig.model_validate({"http": {"token_credential": "command-token"}}).http
    assert resolve_access(http, environ={"CREDENTIALS_DIRECTORY": str(tmp_path)}).warnings == ()


def test_serve_warns_at_start_and_in_the_state(start: Callable[..., Served], tmp_path: Path) -> None:
    token = tmp_path / "command.token"
    token.write_text(COMMAND + "\n")
    token.chmod(0o644)
    config = write_config(tmp_path / "hexapod.toml", 'token_file = "command.token"\nobserve_token_env = "HX_OBS"')
    served = start("--config", str(config), zenoh=False, env={"HX_OBS": OBSERVE})
    served.ready()
    warning = f"http.token_file ({token}): the token file has mode 0644, so every user of this machine can read it"
    served.log_has(warning)
    state = served.http.get("/v1/state", headers=bearer(OBSERVE))
    assert state.status_code == 200, state.text
    assert [w for w in state.json()["warnings"] if warning in w], state.json()["warnings"]
    assert COMMAND not in served.stderr(), "the warning names the file, never the token"
    served.signal(signal.SIGTERM)
    assert served.wait(timeout=15) == 0, served.stderr()
