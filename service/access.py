"""Who the REST API answers: the `[http]` section's tokens read from their sources, checked, and the exposure rule.

`resolve_access` turns a validated `service.config.HttpSection` into an `HttpAccess` (plain data, which the daemon
hands to its HTTP process as JSON); `hexapod serve` and `check-config` refuse what it refuses, naming the key.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import math
import os
import re
import stat
import string
import struct
from collections.abc import Mapping
from dataclasses import dataclass

from pydantic import TypeAdapter

from service import config_defaults as defaults
from service.config import ConfigError, HttpSection

__all__ = [
    "ACCESS_FRAME",
    "ACCESS_FRAME_LIMIT",
    "MIN_TOKEN_BITS",
    "MIN_TOKEN_LENGTH",
    "HttpAccess",
    "is_loopback",
    "resolve_access",
    "token_bits",
    "token_classes",
]

# What the shipped deploy/hexapod.toml once held, and what people type when they mean to fill it in later.
_PLACEHOLDERS = ("CHANGE-ME", "CHANGEME", "CHANGE_ME")
MIN_TOKEN_LENGTH = 16
MIN_TOKEN_BITS = 96
"""The least a token may be worth by `token_bits`. A ``secrets.token_urlsafe(16)`` (22 characters, 128 random bits)
scored 102 or more in 200 000 draws: one is refused about once in 40 million (all of one class, or six of its
characters falling into the patterns by chance), a ``token_urlsafe(32)`` never in practice (below 1e-16). 16
random characters of all four classes score 105; of letters and digits only, 95 (their real worth: 95.3 bits)."""
# The character classes of a token (printable ASCII without the space) and how many characters each holds.
_CLASSES = (("lowercase letters", string.ascii_lowercase), ("uppercase letters", string.ascii_uppercase),
            ("digits", string.digits), ("symbols", string.punctuation))
_TOKEN_CHARS = re.compile(r"[\x21-\x7e]+")  # printable ASCII without spaces: what a Bearer header can carry
_LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")
_WILDCARD_ADDRESSES = ("", "0.0.0.0", "::")
_NEW_TOKEN = "python3 -c 'import secrets; print(secrets.token_urlsafe(32))'"
# The mode bits that make a token file a warning: others may read it (any local user learns the token), others or
# the group may write it (someone can put in a token they know, which the next start accepts). Group read is
# fine: the shipped layout lets the service's group read what it does not own (root:hexapod 0640), and
# systemd's credentials, which the service reads instead, are private to it (they are not checked).
_EXPOSED_BITS = stat.S_IROTH | stat.S_IWOTH | stat.S_IWGRP


@dataclass(frozen=True, slots=True)
class HttpAccess:
    """Who the REST API answers, resolved from the `[http]` section: the tokens read from their sources.

    Plain data, so the daemon hands it to its HTTP process as JSON (`to_json`, `from_json`).
    With neither token the API is open (loopback, or `allow_unauthenticated`); otherwise everything but the
    liveness and readiness probes needs a token, commands the command one.
    """

    command_token: str | None = dataclasses.field(default=None, repr=False)
    observe_token: str | None = dataclasses.field(default=None, repr=False)
    allowed_hosts: tuple[str, ...] = _LOOPBACK_NAMES
    cors_origins: tuple[str, ...] = ()
    max_body_bytes: int = defaults.Http().max_body_bytes
    warnings: tuple[str, ...] = ()  # said at every start, and in GET /v1/state
    notes: tuple[str, ...] = ()  # what `check-config` could not check from outside the service

    @property
    def authenticated(self) -> bool:
        """True if requests need a token (either scope's is configured)."""
        return self.command_token is not None or self.observe_token is not None

    def to_json(self) -> bytes:
        return _ACCESS_JSON.dump_json(self)

    @classmethod
    def from_json(cls, data: bytes) -> HttpAccess:
        """The inverse of `to_json`.

        Raises:
            ValueError: not what `to_json` writes (say, from another install); pydantic's ValidationError.
        """
        return _ACCESS_JSON.validate_json(data, strict=True)


_ACCESS_JSON = TypeAdapter(HttpAccess)
# How the daemon hands an `HttpAccess` to its HTTP process: this 4-byte big-endian length, then `to_json`
# (service.api.supervisor.send_access). A few hundred bytes; beyond the limit the peer is broken.
ACCESS_FRAME = struct.Struct("!I")
ACCESS_FRAME_LIMIT = 65536


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback addresses: only this machine can reach a server bound there.

    Args:
        host: a bind address or name, as in `http.host` (IPv6 with or without brackets).

    Returns:
        False for wildcards (``0.0.0.0``, ``::``), other addresses, and names other than ``localhost``, which
        may resolve to any interface.
    """
    if host.lower().rstrip(".") == "localhost":
        return True
    try:
        address = ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        return False  # a name: it may resolve to any interface
    if isinstance(address, ipaddress.IPv6Address) and address.ipv4_mapped is not None:
        address = address.ipv4_mapped  # ::ffff:127.0.0.1, which Python 3.11 does not call loopback
    return address.is_loopback


def token_classes(token: str) -> tuple[str, ...]:
    """The names of the character classes ``token`` uses: lowercase and uppercase letters, digits, symbols."""
    return tuple(name for name, chars in _CLASSES if any(c in chars for c in token))


def token_bits(token: str) -> float:
    """An estimate of how hard ``token`` is to guess, in bits: what `MIN_TOKEN_BITS` is checked against.

    Each character is worth log2 of the pool its classes make together (26 lowercase letters, 26 uppercase,
    10 digits, 32 symbols: the sizes of the classes the token uses, added up), except one that a guesser
    following patterns would try first, which is worth nothing: a character continuing the step of the two
    before it (``aaa``, ``abc``, ``2468``, ``zyx``), or ending a pair of characters seen earlier in the token
    (``abab``, ``passwordpassword``). A random token loses almost nothing to those rules (about one character
    in a hundred falls into them by chance); what a person makes up loses most of its length.

    Args:
        token: printable ASCII without spaces.

    Returns:
        The estimate; 0 for an empty token.
    """
    pool = sum(len(chars) for _, chars in _CLASSES if any(c in chars for c in token))
    if pool < 2:
        return 0.0
    predictable = 0
    for i in range(len(token)):
        steps = i >= 2 and ord(token[i]) - ord(token[i - 1]) == ord(token[i - 1]) - ord(token[i - 2])
        if steps or (i >= 1 and token[i - 1:i + 1] in token[:i]):
            predictable += 1
    return (len(token) - predictable) * math.log2(pool)


def _read_token(http: HttpSection, prefix: str, environ: Mapping[str, str], outside_service: bool,
                notes: list[str], warnings: list[str]) -> tuple[str | None, bool]:
    """(the token of one scope or None, whether a source is configured), its key named in every error."""
    if inline := getattr(http, prefix):
        return _checked(inline, f"http.{prefix}"), True
    if path := getattr(http, f"{prefix}_file"):
        key = f"http.{prefix}_file"
        text, mode = _read_file(path, key)
        token = _checked(text, f"{key} ({path})")
        if exposed := _exposure(mode):
            warnings.append(f"{key} ({path}): the token file has mode {stat.S_IMODE(mode):04o}, so {exposed}: "
                            f"chmod 600 {path} (or 640, if its group must read it)")
        return token, True
    if name := getattr(http, f"{prefix}_env"):
        if name not in environ:
            raise ConfigError(f"http.{prefix}_env: environment variable {name} is not set")
        return _checked(environ[name], f"http.{prefix}_env ({name})"), True
    if name := getattr(http, f"{prefix}_credential"):
        directory = environ.get("CREDENTIALS_DIRECTORY")
        if directory is None:
            if outside_service:
                notes.append(f"http.{prefix}_credential {name!r} is read when the service starts (not checked here)")
                return None, True
            raise ConfigError(f"http.{prefix}_credential: $CREDENTIALS_DIRECTORY is not set: systemd sets it for "
                              f"a unit with LoadCredential={name}:PATH (see deploy/hexapod.service)")
        path = os.path.join(directory, name)
        text, _ = _read_file(path, f"http.{prefix}_credential")
        return _checked(text, f"http.{prefix}_credential ({name})"), True
    return None, False


def _read_file(path: str, key: str) -> tuple[str, int]:
    """(the first 4 KiB of the file at ``path``, its mode): the mode of the file read, not of what the path names
    a moment later."""
    try:
        with open(path, encoding="utf-8") as f:
            return f.read(4096), os.fstat(f.fileno()).st_mode
    except OSError as exc:
        raise ConfigError(f"{key}: cannot read {path}: {exc.strerror or exc}") from exc
    except UnicodeDecodeError:
        raise ConfigError(f"{key}: {path} is not UTF-8 text") from None


def _exposure(mode: int) -> str:
    """Who besides its owner (and its group's readers) the mode `mode` lets at a token file; "" for nobody."""
    if not mode & _EXPOSED_BITS:
        return ""
    who = []
    if mode & stat.S_IROTH:
        who.append("every user of this machine can read it")
    if mode & stat.S_IWOTH:
        who.append("every user can change it")
    elif mode & stat.S_IWGRP:
        who.append("its group can change it")
    return " and ".join(who)


def _checked(raw: str, where: str) -> str:
    token = raw.strip()  # a file's trailing newline is not part of the token
    if any(p in token.upper() for p in _PLACEHOLDERS):
        raise ConfigError(f"{where}: the token is the shipped placeholder CHANGE-ME: make one with {_NEW_TOKEN}")
    if len(token) < MIN_TOKEN_LENGTH:
        raise ConfigError(f"{where}: the token is {len(token)} characters, too easy to guess: at least "
                          f"{MIN_TOKEN_LENGTH} are needed; make one with {_NEW_TOKEN}")
    if not _TOKEN_CHARS.fullmatch(token):
        raise ConfigError(f"{where}: the token has spaces or characters other than printable ASCII, which an "
                          "'Authorization: Bearer' header cannot carry")
    classes = token_classes(token)
    if len(classes) == 1:
        # A token of one class is a word, a phrase or a number someone chose far more often than a random string,
        # and the estimate cannot see words; every generator in the documentation mixes classes.
        raise ConfigError(f"{where}: the token is too easy to guess: it has only {classes[0]}; make one with "
                          f"{_NEW_TOKEN}")
    bits = token_bits(token)
    if bits < MIN_TOKEN_BITS:
        raise ConfigError(f"{where}: the token is too easy to guess: about {bits:.0f} bits by the estimate of "
                          f"docs/deploy.md (runs, sequences and repeats count nothing), at least {MIN_TOKEN_BITS} "
                          f"are needed; make one with {_NEW_TOKEN}")
    return token


def resolve_access(
    http: HttpSection,
    *,
    environ: Mapping[str, str] | None = None,
    token_on_command_line: bool = False,
    outside_service: bool = False,
) -> HttpAccess:
    """Read the tokens from their sources and apply the exposure rule: what `hexapod serve` starts with.

    Args:
        http: the validated `[http]` section.
        environ: where `*_env` and `$CREDENTIALS_DIRECTORY` are looked up (default: this process's environment).
        token_on_command_line: the command token came from ``--token`` (a warning: ``ps`` shows it).
        outside_service: `check-config`: a systemd credential is not readable here, so it is noted, not read.

    Returns:
        The tokens, the Host allow-list (loopback names, `http.host` unless a wildcard, `http.allowed_hosts`),
        the CORS origins, the body limit and the warnings to repeat at every start (a token file others may
        read or change, an API open beyond loopback, a token on the command line).

    Raises:
        ConfigError: a token source cannot be read, a token is the placeholder, short, unprintable, of one
            character class or worth less than `MIN_TOKEN_BITS` by `token_bits`, both scopes have the same
            token, or a non-loopback `http.host` has no token without `http.allow_unauthenticated = true`; the
            message names the key.
    """
    env = os.environ if environ is None else environ
    notes: list[str] = []
    warnings: list[str] = []
    command, command_set = _read_token(http, "token", env, outside_service, notes, warnings)
    observe, observe_set = _read_token(http, "observe_token", env, outside_service, notes, warnings)
    if command is not None and command == observe:
        raise ConfigError("http: the observe token and the command token are the same, so observing would "
                          "command too: give each scope its own")
    where = f"{http.host}:{http.port}"
    if not is_loopback(http.host) and not (command_set or observe_set):
        if not http.allow_unauthenticated:
            raise ConfigError(
                f"http.host = {http.host!r} is reachable from other machines and no token is configured: set "
                "http.token_file (or token_credential, token_env, observe_token_file...), or "
                "http.allow_unauthenticated = true to let anyone who reaches it move the robot")
        warnings.append(f"the REST API on {where} needs no token (http.allow_unauthenticated = true): anyone who "
                        "reaches it can move the robot")
    if token_on_command_line:
        warnings.append("the command token was given with --token, where every user of this machine sees it "
                        "(ps): use http.token_file, token_env or token_credential instead")
    named = () if http.host in _WILDCARD_ADDRESSES else (http.host.lower().strip("[]"),)
    hosts = tuple(dict.fromkeys((*_LOOPBACK_NAMES, *named, *http.allowed_hosts)))
    return HttpAccess(command_token=command, observe_token=observe, allowed_hosts=hosts,
                      cors_origins=http.cors_origins, max_body_bytes=http.max_body_bytes,
                      warnings=tuple(warnings), notes=tuple(notes))
