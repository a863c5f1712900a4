"""`[http]` access settings: where the tokens come from, which are refused, the exposure rule, the Host list.

`resolve_access` is what `hexapod serve` and `hexapod check-config` run on the `[http]` section; these tests
call it directly on real files and environments. tests/deploy/test_serve_auth.py runs the same rules through
the real `hexapod serve` and `check-config`.
"""

from __future__ import annotations

import secrets
from pathlib import Path

import pytest

from service.access import HttpAccess, is_loopback, resolve_access
from service.config import ConfigError, DaemonConfig, HttpSection, load_config

COMMAND = secrets.token_urlsafe(32)
OBSERVE = secrets.token_urlsafe(32)


def http(**keys: object) -> HttpSection:
    """An `[http]` section as a file would give it (validated like one)."""
    return DaemonConfig.model_validate({"http": keys}).http


def test_each_source_gives_the_token_and_the_file_loses_its_newline(tmp_path: Path) -> None:
    token_file = tmp_path / "command.token"
    token_file.write_text(COMMAND + "\n")
    token_file.chmod(0o600)  # as the installer writes it; readable by others it is a warning
    credentials = tmp_path / "credentials"
    credentials.mkdir()
    (credentials / "observe-token").write_text(OBSERVE + "\n")
    cases = {
        "inline": (http(token=COMMAND, observe_token=OBSERVE), {}),
        "file and env": (http(token_file=str(token_file), observe_token_env="HX_OBSERVE"), {"HX_OBSERVE": OBSERVE}),
        "env and credential": (http(token_env="HX_COMMAND", observe_token_credential="observe-token"),
                               {"HX_COMMAND": COMMAND, "CREDENTIALS_DIRECTORY": str(credentials)}),
    }
    for name, (section, env) in cases.items():
        access = resolve_access(section, environ=env)
        assert (access.command_token, access.observe_token) == (COMMAND, OBSERVE), name
        assert access.authenticated and access.warnings == (), name


def test_a_relative_token_file_is_relative_to_the_configuration(tmp_path: Path) -> None:
    (tmp_path / "etc").mkdir()
    (tmp_path / "etc" / "observe.token").write_text(OBSERVE)
    config = tmp_path / "etc" / "hexapod.toml"
    config.write_text('[http]\nobserve_token_file = "observe.token"\n')
    assert resolve_access(load_config(config).http, environ={}).observe_token == OBSERVE


@pytest.mark.parametrize(
    ("keys", "env", "named"),
    [
        ({"token": "CHANGE-ME"}, {}, "http.token: the token is the shipped placeholder CHANGE-ME"),
        ({"token": "please-change-me-now"}, {}, "placeholder"),  # long enough, still the placeholder
        ({"token": "fifteen-chars-x"}, {}, "http.token: the token is 15 characters"),
        ({"observe_token": "short"}, {}, "http.observe_token: the token is 5 characters"),
        ({"token": "has spaces in the middle of it"}, {}, "printable ASCII"),
        ({"token_env": "HX_MISSING"}, {}, "http.token_env: environment variable HX_MISSING is not set"),
        ({"token_env": "HX_SHORT"}, {"HX_SHORT": "abc"}, "http.token_env (HX_SHORT): the token is 3 characters"),
        ({"token_credential": "command-token"}, {}, "http.token_credential: $CREDENTIALS_DIRECTORY is not set"),
        ({"token_file": "/nonexistent/command.token"}, {}, "http.token_file: cannot read /nonexistent/command.token"),
        ({"token": COMMAND, "observe_token": COMMAND}, {}, "the observe token and the command token are the same"),
        ({"host": "0.0.0.0"}, {}, "http.allow_unauthenticated = true"),
        ({"host": "192.168.10.21"}, {}, "http.host = '192.168.10.21' is reachable from other machines"),
        ({"host": "hexapod-1.lab.example"}, {}, "no token is configured"),
    ],
)
def test_refusals_name_the_key_and_the_cause(keys: dict[str, object], env: dict[str, str], named: str) -> None:
    with pytest.raises(ConfigError, match=named.replace("$", r"\$").replace("(", r"\(").replace(")", r"\)")):
        resolve_access(http(**keys), environ=env)


def test_an_empty_token_file_is_refused(tmp_path: Path) -> None:
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(ConfigError, match=r"http.token_file \(.*empty\): the token is 0 characters"):
        resolve_access(http(token_file=str(tmp_path / "empty")), environ={})


@pytest.mark.parametrize(
    ("keys", "named"),
    [
        ({"token": COMMAND, "token_file": "/etc/hexapod/command.token"}, "http.token, http.token_file"),
        ({"observe_token_env": "X", "observe_token_credential": "y"}, "http.observe_token_env, "
                                                                      "http.observe_token_credential"),
        ({"token_env": "1BAD"}, "http.token_env"),
        ({"token_credential": "../escape"}, "http.token_credential"),
        ({"allowed_hosts": ["bad host"]}, "http.allowed_hosts"),
        ({"cors_origins": ["*"]}, "http.cors_origins"),
        ({"cors_origins": ["https://lab.example/path"]}, "http.cors_origins"),
        ({"max_body_bytes": 0}, "http.max_body_bytes"),
    ],
)
def test_invalid_keys_are_refused_when_the_file_is_read(keys: dict[str, object], named: str) -> None:
    with pytest.raises(ConfigError, match=named):
        DaemonConfig().with_overrides({f"http.{k}": v for k, v in keys.items()})


def test_allow_unauthenticated_warns_and_is_needed_only_off_loopback() -> None:
    exposed = resolve_access(http(host="0.0.0.0", port=8123, allow_unauthenticated=True), environ={})
    assert not exposed.authenticated
    assert len(exposed.warnings) == 1
    assert "0.0.0.0:8123 needs no token (http.allow_unauthenticated = true)" in exposed.warnings[0]
    for host in ("127.0.0.1", "::1", "localhost", "127.0.0.2"):
        assert resolve_access(http(host=host), environ={}).warnings == (), host
    # With a token the flag changes nothing, and there is nothing to warn about.
    assert resolve_access(http(host="0.0.0.0", token=COMMAND, allow_unauthenticated=True), environ={}).warnings == ()


def test_a_token_on_the_command_line_warns() -> None:
    access = resolve_access(http(token=COMMAND), environ={}, token_on_command_line=True)
    assert access.command_token == COMMAND
    assert any("--token" in w and "ps" in w for w in access.warnings), access.warnings


def test_check_config_notes_a_credential_it_cannot_read() -> None:
    access = resolve_access(http(host="0.0.0.0", token_credential="command-token"), environ={}, outside_service=True)
    assert access.command_token is None
    assert access.notes == ("http.token_credential 'command-token' is read when the service starts (not checked here)",)


def test_host_allow_list_is_loopback_the_bind_name_and_the_configured_names() -> None:
    assert resolve_access(http(), environ={}).allowed_hosts == ("localhost", "127.0.0.1", "::1")
    named = resolve_access(http(host="Hexapod-1.lab.example", token=COMMAND, allowed_hosts=["10.0.0.7", "[fe80::1]"]),
                           environ={})
    assert named.allowed_hosts == ("localhost", "127.0.0.1", "::1", "hexapod-1.lab.example", "10.0.0.7", "fe80::1")
    wildcard = resolve_access(http(host="0.0.0.0", token=COMMAND), environ={})
    assert "0.0.0.0" not in wildcard.allowed_hosts


@pytest.mark.parametrize(
    ("host", "loopback"),
    [("127.0.0.1", True), ("127.8.9.10", True), ("::1", True), ("[::1]", True), ("localhost", True),
     ("LOCALHOST.", True), ("::ffff:127.0.0.1", True), ("0.0.0.0", False), ("::", False), ("", False),
     ("10.1.2.3", False), ("robot.lab", False)],
)
def test_is_loopback(host: str, loopback: bool) -> None:
    assert is_loopback(host) is loopback


def test_access_crosses_to_the_http_process_as_json_and_keeps_its_secrets_out_of_repr() -> None:
    access = HttpAccess(command_token=COMMAND, observe_token=OBSERVE, allowed_hosts=("localhost", "a.b"),
                        cors_origins=("https://c.d",), max_body_bytes=1234, warnings=("w",))
    assert HttpAccess.from_json(access.to_json()) == access
    assert COMMAND not in repr(access) and OBSERVE not in repr(access)
    with pytest.raises(ValueError):
        HttpAccess.from_json(b'{"max_body_bytes": "1234"}')
