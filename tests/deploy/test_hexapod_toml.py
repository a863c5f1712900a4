"""deploy/hexapod.toml follows the schema: every key, each at its default unless marked a deployment choice.

A line that differs from the default on purpose ends in ``# deployment choice (default <the default, in TOML>)``;
every other key is set to the default of `service.config_defaults`. So a default changed in the schema, a key
added to it or a choice made in the file without saying so fails here until the file follows.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest
from pydantic import BaseModel

from service.config import DaemonConfig

CONFIG = Path(__file__).resolve().parents[2] / "deploy" / "hexapod.toml"
MARK = re.compile(r"#\s*deployment choice \(default (?P<default>.+)\)\s*$")
# What the production file sets on purpose (deploy/hexapod.toml says why, line by line): a choice added there is
# a decision, and named here too.
CHOICES = {"link.url", "http.host", "http.token_credential", "http.observe_token_credential", "zenoh.connect"}


def schema_defaults(model: BaseModel, prefix: str = "") -> dict[str, Any]:
    """Every key of the schema and its default, as TOML reads it (arrays as lists), by dotted name."""
    found: dict[str, Any] = {}
    for name, value in model.model_dump(mode="json").items():
        nested = getattr(model, name)
        if isinstance(nested, BaseModel):
            found |= schema_defaults(nested, f"{prefix}{name}.")
        else:
            found[prefix + name] = value
    return found


def same(a: Any, b: Any) -> bool:
    """Equal as TOML values: 3 and 3.0 are, true and 1 are not."""
    numbers = (int, float)
    kinds_agree = type(a) is type(b) or (
        isinstance(a, numbers) and isinstance(b, numbers) and not isinstance(a, bool) and not isinstance(b, bool))
    return kinds_agree and a == b


def file_lines(text: str) -> tuple[dict[str, tuple[int, Any, str | None]], list[str]]:
    """{dotted key: (line number, value, the marker's default as written or None)}, and what could not be read."""
    found: dict[str, tuple[int, Any, str | None]] = {}
    problems: list[str] = []
    prefix = ""
    for number, line in enumerate(text.splitlines(), 1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        if header := re.fullmatch(r"\[(\w+)\]\s*(#.*)?", stripped):
            prefix = header[1] + "."
            continue
        try:
            ((key, value),) = tomllib.loads(line).items()
        except (tomllib.TOMLDecodeError, ValueError):
            problems.append(f"line {number}: not one key = value on one line: {line!r}")
            continue
        mark = MARK.search(line)
        found[prefix + key] = (number, value, mark["default"] if mark else None)
    return found, problems


def problems(text: str, defaults: Mapping[str, Any]) -> list[str]:
    """What in the configuration file ``text`` does not follow the schema's ``defaults``."""
    found, unread = file_lines(text)
    wrong = list(unread)
    wrong += [f"{key}: in the schema, missing from the file" for key in sorted(defaults.keys() - found.keys())]
    wrong += [f"line {found[key][0]}: {key}: in the file, unknown to the schema"
              for key in sorted(found.keys() - defaults.keys())]
    for key in sorted(found.keys() & defaults.keys()):
        number, value, marked = found[key]
        default = defaults[key]
        if marked is None:
            if not same(value, default):
                wrong.append(f"line {number}: {key} = {value!r}, the default is {default!r}: set the default, or "
                             "end the line in '# deployment choice (default ...)' and say why above it")
            continue
        try:
            stated = tomllib.loads(f"v = {marked}")["v"]
        except tomllib.TOMLDecodeError:
            wrong.append(f"line {number}: {key}: the marker's default {marked!r} is not a TOML value")
            continue
        if not same(stated, default):
            wrong.append(f"line {number}: {key}: the marker says the default is {marked}, it is {default!r}")
        if same(value, default):
            wrong.append(f"line {number}: {key} is marked a deployment choice but is the default")
    return wrong


def test_every_key_is_the_schemas_default_or_a_marked_deployment_choice() -> None:
    assert problems(CONFIG.read_text(), schema_defaults(DaemonConfig())) == []


def test_the_deployment_choices_are_the_production_ones() -> None:
    found, _ = file_lines(CONFIG.read_text())
    assert {key for key, (_, _, marked) in found.items() if marked is not None} == CHOICES


TEXT = '''robot = "default"
[loop]
rate_hz = 500
# why
watchdog_ms = 50  # deployment choice (default 100)
'''
DEFAULTS = {"robot": "default", "loop.rate_hz": 500, "loop.watchdog_ms": 100}


@pytest.mark.parametrize(("text", "defaults", "says"), [
    (TEXT, {**DEFAULTS, "loop.rate_hz": 400}, "loop.rate_hz = 500, the default is 400"),  # a default changed
    (TEXT, {**DEFAULTS, "loop.watchdog_ms": 200}, "the marker says the default is 100, it is 200"),
    (TEXT, {**DEFAULTS, "loop.watchdog_ms": 50}, "marked a deployment choice but is the default"),
    (TEXT, {**DEFAULTS, "loop.stale_min_ms": 50.0}, "loop.stale_min_ms: in the schema, missing from the file"),
    (TEXT + "idle_read_ms = 10\n", DEFAULTS, "loop.idle_read_ms: in the file, unknown to the schema"),
    (TEXT.replace("500", "250"), DEFAULTS, "loop.rate_hz = 250, the default is 500"),  # a choice not marked
    (TEXT.replace("500", "500.5"), DEFAULTS, "loop.rate_hz = 500.5"),
    (TEXT.replace('"default"', "true"), DEFAULTS, "robot = True, the default is 'default'"),
    (TEXT + "listen = [\n  'a',\n]\n", {**DEFAULTS, "loop.listen": ["a"]}, "not one key = value on one line"),
])
def test_the_check_finds_a_file_that_does_not_follow(text: str, defaults: dict[str, Any], says: str) -> None:
    assert problems(TEXT, DEFAULTS) == []
    found = problems(text, defaults)
    assert any(says in line for line in found), found
