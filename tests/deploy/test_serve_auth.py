"""`hexapod serve` and `hexapod check-config` on the REST API's exposure: the real commands, end to end.

A non-loopback address without a token refuses to start (exit status 2, naming the setting) unless
`http.allow_unauthenticated` says so, and then the daemon warns in its log and in GET /v1/state. Tokens from a
file, an environment variable and a systemd credential reach the HTTP process (the daemon's default), which
enforces the two scopes; a token on the command line works and warns; placeholder and short tokens are refused.
The daemons run on the built-in simulated MCU, HTTP on free ports (clients on 127.0.0.1 only), Zenoh off.
"""

from __future__ import annotations

import secrets
import signal
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.deploy import test_serve
from tests.deploy.test_serve import Served, hexapod_command, probe_tcp
from tests.net import free_port

# test_serve's `serve` fixture, here as `start`: start(*flags) runs a `hexapod serve` child, killed at the end.
start = test_serve.serve

COMMAND = secrets.token_urlsafe(32)
OBSERVE = secrets.token_urlsafe(32)
JSON = {"Content-Type": "application/json"}
EXIT_BAD_CONFIG = 2  # the unit's RestartPreventExitStatus


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def write_config(path: Path, http: str) -> Path:
    path.write_text(f"[link]\nurl = \"sim://\"\n[http]\n{http}\n")
    return path


def refused(served: Served) -> str:
    """The stderr of a `hexapod serve` that must exit with the bad-configuration status before serving."""
    assert served.wait(timeout=60) == EXIT_BAD_CONFIG, served.stderr()
    assert probe_tcp(served.port) != "accepts"
    return served.stderr()


def stop(served: Served) -> None:
    served.signal(signal.SIGTERM)
    assert served.wait(timeout=15) == 0, served.stderr()


def check_config(path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*hexapod_command(), "check-config", str(path)], capture_output=True, text=True,
                          timeout=60, check=False)


def test_a_non_loopback_address_without_a_token_refuses_to_start(start: Callable[..., Served]) -> None:
    served = start("--http", f"0.0.0.0:{free_port()}", zenoh=False)
    err = refused(served)
    assert "http.host = '0.0.0.0' is reachable from other machines and no token is configured" in err
    assert "http.allow_unauthenticated = true" in err and "http.token_file" in err
    assert not served.notify.since(0.0), "nothing was started, so nothing was announced"


def test_allow_unauthenticated_serves_and_warns_at_start_and_in_the_state(
    start: Callable[..., Served], tmp_path: Path
) -> None:
    # The one test that binds beyond loopback, because that is the rule under test; it talks to 127.0.0.1 only.
    port = free_port()
    config = write_config(tmp_path / "open.toml", f'host = "0.0.0.0"\nport = {port}\nallow_unauthenticated = true')
    served = start("--config", str(config), "--http", f"0.0.0.0:{port}", zenoh=False, http_port=port)
    served.ready()
    warning = f"the REST API on 0.0.0.0:{port} needs no token (http.allow_unauthenticated = true)"
    served.log_has(warning)
    state = served.http.get("/v1/state")
    assert state.status_code == 200, state.text
    assert any(warning in w for w in state.json()["warnings"]), state.json()["warnings"]
    stop(served)


def test_tokens_from_a_file_and_a_credential_reach_the_http_process(
    start: Callable[..., Served], tmp_path: Path
) -> None:
    (tmp_path / "command.token").write_text(COMMAND + "\n")
    (tmp_path / "command.token").chmod(0o600)  # readable by others it would be a warning in the state
    credentials = tmp_path / "credentials"
    credentials.mkdir()
    (credentials / "observe-token").write_text(OBSERVE + "\n")
    config = write_config(tmp_path / "hexapod.toml",
                          'token_file = "command.token"\nobserve_token_credential = "observe-token"')
    served = start("--config", str(config), zenoh=False, env={"CREDENTIALS_DIRECTORY": str(credentials)})
    served.ready()
    http = served.http
    assert http.get("/healthz").status_code == 200
    assert http.get("/v1/state").status_code == 401
    assert http.get("/metrics").status_code == 401
    observed = http.get("/v1/state", headers=bearer(OBSERVE))
    assert observed.status_code == 200 and observed.json()["warnings"] == []
    assert http.get("/metrics", headers=bearer(OBSERVE)).status_code == 200
    assert http.post("/v1/enable", headers=bearer(OBSERVE) | JSON).status_code == 403
    assert http.post("/v1/enable", headers=bearer(COMMAND) | JSON).json() == {"mode": "enabled"}
    assert http.post("/v1/disable", headers=bearer(COMMAND) | JSON).json() == {"mode": "disabled"}
    assert COMMAND not in served.stderr() and OBSERVE not in served.stderr(), "tokens are never logged"
    stop(served)


def test_a_token_on_the_command_line_works_and_warns(start: Callable[..., Served]) -> None:
    served = start("--token", COMMAND, zenoh=False, env={"HX_OBSERVE": OBSERVE})
    served.ready()
    served.log_has("the command token was given with --token")
    state = served.http.get("/v1/state", headers=bearer(COMMAND))
    assert state.status_code == 200, state.text
    assert any("--token" in w for w in state.json()["warnings"]), state.json()
    assert served.http.get("/v1/state").status_code == 401
    stop(served)


def test_an_observe_token_from_the_environment(start: Callable[..., Served], tmp_path: Path) -> None:
    config = write_config(tmp_path / "env.toml", 'observe_token_env = "HX_OBSERVE"')
    served = start("--config", str(config), zenoh=False, env={"HX_OBSERVE": OBSERVE})
    served.ready()
    assert served.http.get("/v1/pose", headers=bearer(OBSERVE)).status_code == 200
    # No command token at all: nobody can command, and the observe token is told why.
    assert served.http.post("/v1/enable", headers=bearer(OBSERVE) | JSON).status_code == 403
    stop(served)


@pytest.mark.parametrize(
    ("args", "http", "named"),
    [
        (["--token", "CHANGE-ME"], "", "--token: the token is the shipped placeholder CHANGE-ME"),
        (["--token-file", "short.token"], "", "--token-file (short.token): the token is 10 characters"),
        ([], 'token_file = "short.token"', "http.token_file"),
        ([], 'token_credential = "command-token"', "$CREDENTIALS_DIRECTORY is not set"),
    ],
)
def test_serve_refuses_placeholder_short_and_unreadable_tokens(
    start: Callable[..., Served], tmp_path: Path, args: list[str], http: str, named: str
) -> None:
    (tmp_path / "short.token").write_text("0123456789\n")
    config = write_config(tmp_path / "bad.toml", http)
    err = refused(start("--config", str(config), *args, zenoh=False))
    assert named in err, err


@pytest.mark.parametrize(
    ("http", "named"),
    [
        ('token = "CHANGE-ME"', "http.token: the token is the shipped placeholder CHANGE-ME"),
        ('observe_token = "fifteen-chars-x"', "http.observe_token: the token is 15 characters"),
        ('host = "0.0.0.0"', "http.allow_unauthenticated = true"),
        ('token_env = "HX_SURELY_UNSET_VARIABLE"', "environment variable HX_SURELY_UNSET_VARIABLE is not set"),
    ],
)
def test_check_config_refuses_what_serve_would(tmp_path: Path, http: str, named: str) -> None:
    result = check_config(write_config(tmp_path / "bad.toml", http))
    assert result.returncode == 1, result.stdout
    assert named in result.stderr, result.stderr


def test_check_config_accepts_an_exposed_api_it_is_told_to_and_says_so(tmp_path: Path) -> None:
    result = check_config(write_config(tmp_path / "open.toml", 'host = "0.0.0.0"\nallow_unauthenticated = true'))
    assert result.returncode == 0, result.stderr
    assert "no token: open to whoever reaches it" in result.stdout
    assert "needs no token (http.allow_unauthenticated = true)" in result.stdout

