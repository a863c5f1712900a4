"""A token too easy to guess is refused at start: of one character class, or worth less than `MIN_TOKEN_BITS` by
`token_bits` (the rule docs/deploy.md documents). Property-tested: every token the documentation tells users to make
passes, and the low-entropy families (repeated, sequential, single-class) fail; `hexapod serve` exits with the
bad-configuration status naming the key, and `check-config` refuses the same.
"""

from __future__ import annotations

import base64
import random
import re
import secrets
import string
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from service.access import MIN_TOKEN_BITS, MIN_TOKEN_LENGTH, resolve_access, token_bits, token_classes
from service.config import ConfigError, DaemonConfig
from tests.deploy import test_serve
from tests.deploy.test_serve import Served
from tests.deploy.test_serve_auth import check_config, refused, write_config

start = test_serve.serve  # the `serve` fixture, as `start`

ROOT = Path(__file__).resolve().parents[2]
PRINTABLE = "".join(chr(c) for c in range(0x21, 0x7F))  # what a token may hold
CLASSES = (string.ascii_lowercase, string.ascii_uppercase, string.digits, string.punctuation)


def _access(token: str) -> None:
    resolve_access(DaemonConfig.model_validate({"http": {"token": token}}).http, environ={})


# Too easy to guess, or (a repeat of) the old placeholder, which the daemon names as such.
_REFUSED = r"^http\.token: the token is (too easy to guess: |the shipped placeholder)"


def _refused(token: str) -> str:
    with pytest.raises(ConfigError, match=_REFUSED) as refusal:
        _access(token)
    return str(refusal.value)


def _urlsafe(seed: int, nbytes: int) -> str:
    # What secrets.token_urlsafe(nbytes) prints, from a seeded generator: hypothesis then picks seeds, not bytes,
    # so it cannot shrink to 16 zero bytes ('AAAAAAAAAAAAAAAAAAAAAA'), which token_urlsafe gives once in 2**128.
    raw = random.Random(seed).randbytes(nbytes)
    return base64.urlsafe_b64encode(raw).rstrip(b"=").decode()


def test_the_documentation_tells_users_to_make_tokens_of_16_bytes_or_more() -> None:
    # The commands that make tokens, wherever a user reads one; each must be one the property below covers.
    places = [ROOT / "docs/deploy.md", ROOT / "deploy/hexapod.toml", ROOT / "deploy/install.sh",
              ROOT / "service/access.py"]
    made = [int(n) for place in places for n in re.findall(r"secrets\.token_urlsafe\((\d+)\)", place.read_text())]
    assert made and all(n >= 16 for n in made), made
    assert not any(re.search(r"secrets\.token_(hex|bytes)\(", place.read_text()) for place in places)


@given(seed=st.integers(0, 2**64), nbytes=st.integers(16, 64))
def test_every_token_urlsafe_of_16_bytes_or_more_passes(seed: int, nbytes: int) -> None:
    token = _urlsafe(seed, nbytes)
    assert token_bits(token) >= MIN_TOKEN_BITS, token
    _access(token)


def test_real_tokens_pass() -> None:
    # secrets itself, as the installer runs it (token_urlsafe(32)) and at the least the documentation allows.
    for nbytes in (16, 32):
        for _ in range(2000):
            _access(secrets.token_urlsafe(nbytes))


@given(unit=st.text(PRINTABLE, min_size=1, max_size=8), length=st.integers(MIN_TOKEN_LENGTH, 128))
@example(unit="a", length=16)
@example(unit="ab", length=16)
@example(unit="Aa1!", length=16)
@example(unit="Pa55word", length=24)
@example(unit="CHANGEME", length=16)  # found by hypothesis: refused as the placeholder, which it is
def test_repeated_strings_fail(unit: str, length: int) -> None:
    token = (unit * length)[:length]
    assert token_bits(token) < MIN_TOKEN_BITS, token
    _refused(token)


@st.composite
def _sequences(draw: st.DrawFn) -> str:
    """1 to 3 runs, each a constant step through consecutive characters (letters, digits, or all printable ones):
    ``abcdef``, ``97531``, ``ACEGIK``, ``!#%')+``."""
    runs = []
    for _ in range(draw(st.integers(1, 3))):
        alphabet = draw(st.sampled_from((*CLASSES[:3], PRINTABLE)))
        step = draw(st.sampled_from((-3, -2, -1, 1, 2, 3)))
        first = draw(st.integers(0, len(alphabet) - 1))
        longest = (len(alphabet) - 1 - first) // step + 1 if step > 0 else first // -step + 1
        length = draw(st.integers(min(4, longest), longest))
        runs.append("".join(alphabet[first + i * step] for i in range(length)))
    token = "".join(runs)
    if len(token) < MIN_TOKEN_LENGTH:  # repeated to the least length the daemon reads
        token = (token * MIN_TOKEN_LENGTH)[:MIN_TOKEN_LENGTH]
    return token


@given(token=_sequences())
@example(token="abcdefghijklmnop")
@example(token="0123456789012345")
@example(token="abcdefgh12345678")
@example(token="ABCDEFGHabcdefgh01234567")
@example(token="zyxwvutsrqponmlk")
def test_sequential_strings_fail(token: str) -> None:
    _refused(token)


@given(alphabet=st.sampled_from(CLASSES), data=st.data())
@example(alphabet=string.ascii_lowercase, data=None)
def test_single_class_strings_fail(alphabet: str, data: st.DataObject | None) -> None:
    token = "correcthorsebatterystaple" if data is None else data.draw(st.text(alphabet, min_size=16, max_size=64))
    assert len(token_classes(token)) == 1
    assert "it has only" in _refused(token)


def test_the_floor_lets_a_short_random_token_of_every_class_through_but_not_aaaa() -> None:
    assert token_bits("aaaaaaaaaaaaaaaa") < 10
    assert "it has only lowercase letters" in _refused("aaaaaaaaaaaaaaaa")
    assert 104 < token_bits("k9#Qv2@Lm7$Xp4!Z") < 105  # 16 characters of all four classes, none in a pattern
    _access("k9#Qv2@Lm7$Xp4!Z")
    message = _refused("Aa1!Aa1!Aa1!Aa1!Aa1!")
    assert f"at least {MIN_TOKEN_BITS} are needed" in message and "docs/deploy.md" in message, message


def test_serve_exits_with_the_bad_configuration_status_naming_the_key(
    start: Callable[..., Served], tmp_path: Path
) -> None:
    err = refused(start("--token", "a" * 16, zenoh=False))
    assert "--token: the token is too easy to guess: it has only lowercase letters" in err, err
    config = write_config(tmp_path / "weak.toml", 'observe_token = "Aa1!Aa1!Aa1!Aa1!Aa1!"')
    err = refused(start("--config", str(config), zenoh=False))
    assert "http.observe_token: the token is too easy to guess: about" in err, err


def test_check_config_refuses_a_weak_token(tmp_path: Path) -> None:
    (tmp_path / "weak.token").write_text("abcdefghijklmnopqrstuvwxyz\n")
    (tmp_path / "weak.token").chmod(0o600)
    result = check_config(write_config(tmp_path / "weak.toml", 'token_file = "weak.token"'))
    assert result.returncode == 1, result.stdout
    assert "http.token_file" in result.stderr and "too easy to guess" in result.stderr, result.stderr
