"""The CLI's client commands: talk to a running daemon over its REST API.

`hexapod state | move | enable | disable | stop | reset` are thin: they build one request, print the answer
and turn the outcome into an exit code (0 done, 1 refused by the daemon, 2 daemon unreachable), so scripts can
tell "the robot said no" from "nothing is listening". Standard library only for HTTP: the CLI needs no HTTP
package.

Every subcommand but `state` is a declared command (`service.commands`): its name, help, arguments, the request
body they make, the route it is sent to and the line printed on success all come from the declaration.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import types
import typing
import urllib.error
import urllib.request
from collections.abc import Iterable
from pathlib import Path
from typing import Any, TextIO

from pydantic import BaseModel
from pydantic.fields import FieldInfo

from service import config_defaults as defaults
from service.commands import COMMANDS, Command

__all__ = ["DEFAULT_URL", "EXIT_OK", "EXIT_REFUSED", "EXIT_UNREACHABLE", "TOKEN_ENV", "add_parsers", "run"]

DEFAULT_URL = f"http://{defaults.Http().host}:{defaults.Http().port}"  # where an unconfigured daemon serves
TOKEN_ENV = "HEXAPOD_TOKEN"  # where the client commands look for a token when no flag gives one
EXIT_OK = 0
EXIT_REFUSED = 1
EXIT_UNREACHABLE = 2
_TIMEOUT_S = 10.0

# The one client command that is no command: a read, printed whole.
_STATE = ("state", "GET", "/v1/state", "print the daemon's full state as JSON")
_UNIT = re.compile(r"\[([^\]]+)\]$")  # a field description's unit, "... [mm]"


def _finite(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def add_parsers(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser], commands: Iterable[Command] = COMMANDS
) -> list[str]:
    """Register the client commands on the `hexapod` CLI's subparsers: `state`, and each of ``commands``.

    Each parsed namespace carries ``client_command`` (the subcommand), and for a declared command its
    ``declaration``, so the CLI can dispatch with ``if hasattr(args, "client_command"): return client.run(args)``.

    Returns:
        The subcommands added, in order.
    """
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--url", default=DEFAULT_URL, help=f"daemon base URL (default {DEFAULT_URL})")
    common.add_argument("--token", default=None,
                        help="bearer token, if the daemon has one configured (visible to every user in ps: prefer "
                             f"--token-file or ${TOKEN_ENV})")
    common.add_argument("--token-file", default=None, metavar="FILE",
                        help=f"file holding the bearer token (default: ${TOKEN_ENV}, if set)")

    name, _, _, text = _STATE
    subparsers.add_parser(name, parents=[common], help=text, description=text).set_defaults(client_command=name)
    added = [name]
    # Those that take no arguments first: in `hexapod --help`, the plain commands, then the one with a pose.
    for command in sorted((c for c in commands if c.cli is not None), key=lambda c: c.request is not None):
        assert command.cli is not None
        cli = command.cli
        sub = subparsers.add_parser(cli.name, parents=[common], help=cli.help, description=cli.description or cli.help)
        if command.request is not None:
            _add_arguments(sub, command)
        sub.set_defaults(client_command=cli.name, declaration=command)
        added.append(cli.name)
    return added


def _field_type(info: FieldInfo) -> Any:
    """A field's type, None left out of an optional one and bounds of an annotated one (``float | None``,
    ``Annotated[float, Field(gt=0)] | None``: float)."""
    annotation = info.annotation
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        kept = [a for a in typing.get_args(annotation) if a is not type(None)]
        annotation = kept[0] if len(kept) == 1 else annotation
    if typing.get_origin(annotation) is typing.Annotated:
        annotation = typing.get_args(annotation)[0]
    return annotation


def _add_arguments(parser: argparse.ArgumentParser, command: Command) -> None:
    """The arguments of ``command``'s request (see `service.commands.Cli`)."""
    assert command.request is not None and command.cli is not None
    shown = {option.field: option for option in command.cli.options}
    for name, info in command.request.model_fields.items():
        kind = _field_type(info)
        option = shown.get(name)
        text = option.help if option is not None else (info.description or name)
        if isinstance(kind, type) and issubclass(kind, BaseModel):
            for part, part_info in kind.model_fields.items():
                unit = _UNIT.search(part_info.description or "")
                parser.add_argument(part, type=_finite, metavar=part.upper(), help=unit[1] if unit else None)
        elif kind is bool:
            parser.add_argument(f"--{name}", action="store_true", help=text)
        elif kind in (float, int, str):
            parser.add_argument(f"--{name}", type=_finite if kind is float else kind, default=None,
                                metavar=option.metavar if option is not None else None, help=text)
        else:
            raise TypeError(f"{command.name}: no command-line form for {name}: {info.annotation}")


def _body(command: Command, args: argparse.Namespace) -> dict[str, Any] | None:
    """The request body of ``command`` from the parsed ``args``; an option not given is left out."""
    if command.request is None:
        return None
    body: dict[str, Any] = {}
    for name, info in command.request.model_fields.items():
        kind = _field_type(info)
        if isinstance(kind, type) and issubclass(kind, BaseModel):
            body[name] = {part: getattr(args, part) for part in kind.model_fields}
        elif kind is bool:
            body[name] = bool(getattr(args, name))
        elif getattr(args, name) is not None:
            body[name] = getattr(args, name)
    return body


def _declaration(args: argparse.Namespace) -> Command | None:
    """The declared command of ``args``: the parser's, else the one of that subcommand; None for `state`."""
    declared: Command | None = getattr(args, "declaration", None)
    if declared is not None or args.client_command == _STATE[0]:
        return declared
    return next(c for c in COMMANDS if c.cli is not None and c.cli.name == args.client_command)


def run(args: argparse.Namespace, *, out: TextIO | None = None, err: TextIO | None = None) -> int:
    """Perform the client command in `args` (from a parser built with `add_parsers`).

    Args:
        args: the parsed namespace; needs ``client_command``, ``url``, ``token`` and the command's arguments.
        out, err: where to print the answer and the errors (default: sys.stdout, sys.stderr at call time).

    Returns:
        EXIT_OK (0), EXIT_REFUSED (1: the daemon answered with an error, its message is printed to `err`) or
        EXIT_UNREACHABLE (2: no answer at that URL).
    """
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    command = _declaration(args)
    if command is None:
        method, path, body = _STATE[1], _STATE[2], None
    else:
        method, path, body = command.method, command.path, _body(command, args)
    url = args.url.rstrip("/") + path
    try:
        token = _token(args)
    except OSError as exc:
        print(f"hexapod {args.client_command}: cannot read the token file: {exc}", file=err)
        return EXIT_REFUSED
    try:
        status, payload = _request(method, url, body, token)
    except _Unreachable as exc:
        print(f"hexapod: cannot reach the daemon at {args.url}: {exc}", file=err)
        return EXIT_UNREACHABLE
    if status >= 400:
        print(f"hexapod {args.client_command}: refused ({status}): {describe_error(payload)}", file=err)
        return EXIT_REFUSED
    print(json.dumps(payload, indent=2) if command is None else _summary(command, payload), file=out)
    return EXIT_OK


def _token(args: argparse.Namespace) -> str | None:
    """The token to send: ``--token``, else the contents of ``--token-file``, else ``$HEXAPOD_TOKEN``, else none.

    Raises:
        OSError: the token file cannot be read.
    """
    if getattr(args, "token", None):
        return str(args.token)
    path = getattr(args, "token_file", None)
    if path:
        return Path(path).read_text(encoding="utf-8").strip() or None
    return os.environ.get(TOKEN_ENV) or None


class _Unreachable(Exception):
    """Nothing answered (refused, timed out, name does not resolve); the message says which."""


def _request(method: str, url: str, body: dict[str, Any] | None, token: str | None) -> tuple[int, Any]:
    headers = {"Accept": "application/json"}
    data = None
    if body is not None:
        # allow_nan=False: `move nan 0 0 ...` must fail here, not send a body the server has to reject.
        data = json.dumps(body, allow_nan=False).encode()
        headers["Content-Type"] = "application/json"
    if token:
        headers["Authorization"] = f"Bearer {token}"
    request = urllib.request.Request(url, data=data, method=method, headers=headers)
    try:
        with urllib.request.urlopen(request, timeout=_TIMEOUT_S) as response:
            return response.status, _decode(response.read())
    except urllib.error.HTTPError as exc:
        # An HTTP error is an answer: the daemon is there and said no.
        with exc:
            return exc.code, _decode(exc.read())
    except (urllib.error.URLError, TimeoutError, ConnectionError) as exc:
        reason = exc.reason if isinstance(exc, urllib.error.URLError) else exc
        raise _Unreachable(str(reason)) from exc


def _decode(raw: bytes) -> Any:
    try:
        return json.loads(raw)
    except ValueError:
        return raw.decode(errors="replace")


def describe_error(payload: Any) -> str:
    """One line from an error body: our `{"detail": {...}}`, FastAPI's validation list, or plain text."""
    detail = payload.get("detail", payload) if isinstance(payload, dict) else payload
    if isinstance(detail, dict):
        text = str(detail.get("message") or detail.get("error") or detail)
        reasons = detail.get("reasons")
        if reasons and not any(r in text for r in reasons):
            text += ": " + "; ".join(str(r) for r in reasons)
        return text
    if isinstance(detail, list):
        # FastAPI's 422: [{"loc": ["body", "pose", "x"], "msg": "..."}]
        return "; ".join(
            f"{'.'.join(str(p) for p in item.get('loc', ()) if p != 'body')}: {item.get('msg', '')}"
            if isinstance(item, dict)
            else str(item)
            for item in detail
        )
    return str(detail)


def _summary(command: Command, payload: Any) -> str:
    """The declared success line, from the answer's fields; the answer itself if it has not got them."""
    assert command.cli is not None
    try:
        return command.cli.summary.format(**payload)
    except (TypeError, KeyError, ValueError, IndexError):
        return json.dumps(payload)
