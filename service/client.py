"""The CLI's client commands: talk to a running daemon over its REST API.

`hexapod state | move | enable | disable | stop | reset` are thin: they build one request, print the answer
and turn the outcome into an exit code (0 done, 1 refused by the daemon, 2 daemon unreachable), so scripts can
tell "the robot said no" from "nothing is listening". Standard library only: the CLI needs no HTTP package.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any, TextIO

__all__ = ["DEFAULT_URL", "EXIT_OK", "EXIT_REFUSED", "EXIT_UNREACHABLE", "TOKEN_ENV", "add_parsers", "run"]

DEFAULT_URL = "http://127.0.0.1:8000"
TOKEN_ENV = "HEXAPOD_TOKEN"  # where the client commands look for a token when no flag gives one
EXIT_OK = 0
EXIT_REFUSED = 1
EXIT_UNREACHABLE = 2
_TIMEOUT_S = 10.0

# command -> (method, path); `move` builds its body from its arguments.
_ROUTES: dict[str, tuple[str, str]] = {
    "state": ("GET", "/v1/state"),
    "move": ("POST", "/v1/goal"),
    "enable": ("POST", "/v1/enable"),
    "disable": ("POST", "/v1/disable"),
    "stop": ("POST", "/v1/stop"),
    "reset": ("POST", "/v1/reset"),
}


_AXES = (("x", "mm"), ("y", "mm"), ("z", "mm"), ("roll", "deg"), ("pitch", "deg"), ("yaw", "deg"))


def _finite(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def add_parsers(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register the client commands on the `hexapod` CLI's subparsers.

    Each parsed namespace carries ``client_command`` (the command name), so the CLI can dispatch with
    ``if hasattr(args, "client_command"): return client.run(args)``.
    """
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--url", default=DEFAULT_URL, help=f"daemon base URL (default {DEFAULT_URL})")
    common.add_argument("--token", default=None,
                        help="bearer token, if the daemon has one configured (visible to every user in ps: prefer "
                             f"--token-file or ${TOKEN_ENV})")
    common.add_argument("--token-file", default=None, metavar="FILE",
                        help=f"file holding the bearer token (default: ${TOKEN_ENV}, if set)")

    helps = {
        "state": "print the daemon's full state as JSON",
        "enable": "power the drives and hold the current pose",
        "disable": "drives off; measured poses keep flowing",
        "stop": "controlled stop, then hold",
        "reset": "clear a latched fault",
    }
    for name, text in helps.items():
        sub = subparsers.add_parser(name, parents=[common], help=text, description=text)
        sub.set_defaults(client_command=name)

    move = subparsers.add_parser(
        "move",
        parents=[common],
        help="move the platform to a pose (mm, deg)",
        description="Move to X Y Z (mm) ROLL PITCH YAW (deg, about the fixed base axes).",
    )
    for axis, unit in _AXES:
        move.add_argument(axis, type=_finite, metavar=axis.upper(), help=unit)
    move.add_argument("--duration", type=_finite, default=None, metavar="S", help="take this long (seconds)")
    move.add_argument("--relative", action="store_true", help="add the pose to the current goal")
    move.set_defaults(client_command="move")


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
    method, path = _ROUTES[args.client_command]
    body = _goal_body(args) if args.client_command == "move" else None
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
    print(json.dumps(payload, indent=2) if args.client_command == "state" else _summary(payload), file=out)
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


def _goal_body(args: argparse.Namespace) -> dict[str, Any]:
    pose = {axis: getattr(args, axis) for axis, _ in _AXES}
    body: dict[str, Any] = {"pose": pose, "relative": bool(args.relative)}
    if args.duration is not None:
        body["duration"] = args.duration
    return body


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


def _summary(payload: Any) -> str:
    if isinstance(payload, dict) and "mode" in payload:
        return f"mode: {payload['mode']}"
    if isinstance(payload, dict) and "id" in payload:
        return f"goal {payload['id']} accepted, duration {payload['duration']:.3f} s"
    return json.dumps(payload)
