"""A token file given with ``--token-file`` is named by the flag in its warnings, as in its errors: the user typed
the flag, not `http.token_file`. Logged at start and listed in GET /v1/state, through the real `hexapod serve`."""

from __future__ import annotations

import secrets
import signal
from collections.abc import Callable
from pathlib import Path

from service.cli import access_from_args, build_parser, config_from_args
from tests.deploy import test_serve
from tests.deploy.test_serve import Served
from tests.deploy.test_serve_auth import bearer, write_config

start = test_serve.serve  # the `serve` fixture, as `start`

COMMAND = secrets.token_urlsafe(32)
OBSERVE = secrets.token_urlsafe(32)
SAYS = "the token file has mode 0644, so every user of this machine can read it"


def _readable_token(path: Path) -> Path:
    path.write_text(COMMAND + "\n")
    path.chmod(0o644)
    return path


def _warnings(*argv: str) -> tuple[str, ...]:
    args = build_parser().parse_args(["serve", *argv])
    access = access_from_args(config_from_args(args), args)
    assert access.command_token == COMMAND
    return access.warnings


def test_the_flag_is_named_in_the_warning_and_the_key_without_it(tmp_path: Path) -> None:
    token = _readable_token(tmp_path / "command.token")
    assert _warnings("--token-file", str(token)) == (
        f"--token-file ({token}): {SAYS}: chmod 600 {token} (or 640, if its group must read it)",)
    config = write_config(tmp_path / "hexapod.toml", f'token_file = "{token}"')
    (warning,) = _warnings("--config", str(config))
    assert warning.startswith(f"http.token_file ({token}): {SAYS}")


def test_serve_names_the_flag_at_start_and_in_the_state(start: Callable[..., Served], tmp_path: Path) -> None:
    token = _readable_token(tmp_path / "command.token")
    config = write_config(tmp_path / "hexapod.toml", 'observe_token_env = "HX_OBS"')
    served = start("--config", str(config), "--token-file", str(token), zenoh=False, env={"HX_OBS": OBSERVE})
    served.ready()
    warning = f"--token-file ({token}): {SAYS}"
    served.log_has(warning)
    state = served.http.get("/v1/state", headers=bearer(OBSERVE))
    assert state.status_code == 200, state.text
    assert [w for w in state.json()["warnings"] if w.startswith(warning)], state.json()["warnings"]
    assert "http.token_file" not in served.stderr()
    served.signal(signal.SIGTERM)
    assert served.wait(timeout=15) == 0, served.stderr()
