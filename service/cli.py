"""The `hexapod` command line: the daemon, the simulator and its fault proxy, configuration checks, client commands."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from typing import Any

from service import bus, client
from service.access import HttpAccess, resolve_access
from service.calibrate import cli as calibrate_cli
from service.config import ConfigError, DaemonConfig, load_config, parse_host_port
from service.config_defaults import HTTP, LOOP, ROBOT, ZENOH
from service.sim import cli as sim_cli

__all__ = ["build_parser", "main"]


def _add_serve(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "serve",
        help="run the control daemon",
        description="Run the control daemon. Flags override the configuration file; without either, the daemon "
        f"runs on the built-in simulated STM32 with HTTP on {HTTP.host}:{HTTP.port}.",
    )
    p.add_argument("--config", metavar="FILE", help="TOML configuration file (see deploy/hexapod.toml)")
    p.add_argument("--link", metavar="URL", help="sim://, socket://HOST:PORT or a serial device path")
    p.add_argument("--baud", type=int, help="serial baud rate for a device path")
    p.add_argument("--codec", choices=["binary", "text"], help="wire encoding")
    p.add_argument("--http", metavar="HOST:PORT", help=f"REST API bind address (default {HTTP.host}:{HTTP.port})")
    p.add_argument("--token", help="the command token (every user of this machine sees it in ps: prefer "
                   "--token-file or http.token_file, token_env, token_credential)")
    p.add_argument("--token-file", metavar="FILE", help="file holding the command token")
    p.add_argument("--robot", metavar="NAME", help=f"robot name, namespaces the Zenoh keys (default {ROBOT!r})")
    p.add_argument("--rate", type=int, metavar="HZ", help=f"control loop rate (default {LOOP.rate_hz})")
    p.add_argument("--zenoh-mode", choices=["peer", "client", "router"], help="Zenoh session mode")
    p.add_argument("--zenoh-listen", action="append", metavar="ENDPOINT",
                   help=f"Zenoh listen endpoint (repeatable; default {' '.join(ZENOH.listen)})")
    p.add_argument("--zenoh-connect", action="append", metavar="ENDPOINT", help="Zenoh endpoint to connect to")
    p.add_argument("--no-zenoh", action="store_true", help="do not publish on Zenoh")
    p.add_argument("--geometry", metavar="FILE", help="robot geometry TOML (mm, deg)")
    p.add_argument("--calibration", metavar="FILE", help="potentiometer calibration TOML")
    p.add_argument("--log-level", choices=["debug", "info", "warning", "error"])
    p.add_argument("--log-format", choices=["text", "json"])
    p.set_defaults(func=_serve)


def config_from_args(args: argparse.Namespace) -> DaemonConfig:
    cfg = load_config(args.config)
    overrides: dict[str, Any] = {
        "link.url": args.link,
        "link.baud": args.baud,
        "link.codec": args.codec,
        "http.token": args.token,
        "http.token_file": args.token_file,
        "robot": args.robot,
        "loop.rate_hz": args.rate,
        "zenoh.mode": args.zenoh_mode,
        "zenoh.listen": args.zenoh_listen,
        "zenoh.connect": args.zenoh_connect,
        "zenoh.enabled": False if args.no_zenoh else None,
        "geometry.file": args.geometry,
        "calibration.file": args.calibration,
        "log.level": args.log_level,
        "log.format": args.log_format,
    }
    if args.token is not None or args.token_file is not None:
        # A flag replaces whatever source of the command token the file names (one source per token).
        overrides |= {"http.token": args.token or "", "http.token_file": args.token_file or "",
                      "http.token_env": "", "http.token_credential": ""}
    if args.http:
        host, port = parse_host_port(args.http, what="--http")
        overrides["http.host"], overrides["http.port"] = host, port
    return cfg.with_overrides(overrides)


def access_from_args(cfg: DaemonConfig, args: argparse.Namespace) -> HttpAccess:
    """`resolve_access` for `hexapod serve`: a warning about what a flag gave names the flag, as its errors do.

    Raises:
        ConfigError: as `resolve_access` (naming the key: `_serve` names the flag).
    """
    access = resolve_access(cfg.http, token_on_command_line=args.token is not None)
    return dataclasses.replace(access, warnings=tuple(_named_by_flag(line, args) for line in access.warnings))


def _named_by_flag(message: str, args: argparse.Namespace) -> str:
    """``message`` about a key, naming the flag instead when the value came from one."""
    for flag, key in (("--token", "http.token"), ("--token-file", "http.token_file")):
        if getattr(args, flag[2:].replace("-", "_")) is not None and message.startswith((key + ":", key + " (")):
            return flag + message[len(key):]  # the flag it came from, not the file's key
    return message


def _serve(args: argparse.Namespace) -> int:
    from service.daemon import run_daemon  # the daemon pulls in uvicorn, zenoh...: only when serving

    try:
        cfg = config_from_args(args)
        # Before anything starts: a weak token, an unreadable token file or an exposed API without one is a
        # configuration error (exit status 2, which the unit does not restart on).
        access = access_from_args(cfg, args)
    except ConfigError as exc:
        print(f"hexapod serve: {_named_by_flag(str(exc), args)}", file=sys.stderr)
        return 2
    status: int = run_daemon(cfg, config_path=args.config, access=access)
    return status


def _add_check_config(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "check-config", help="validate a configuration file (and the geometry and calibration it names)"
    )
    p.add_argument("file", metavar="FILE")
    p.set_defaults(func=_check_config)


def _check_config(args: argparse.Namespace) -> int:
    from service.daemon import load_parts

    try:
        cfg = load_config(args.file)
        geometry, _, _ = load_parts(cfg)
        access = resolve_access(cfg.http, outside_service=True)
    except ValueError as exc:  # ConfigError, GeometryError, calibration and limit errors are all ValueErrors
        print(f"{args.file}: {exc}", file=sys.stderr)
        return 1
    print(
        f"{args.file}: ok (robot {cfg.robot!r}, link {cfg.link.url}, http {cfg.http.host}:{cfg.http.port}, "
        f"{cfg.loop.rate_hz} Hz, geometry {cfg.geometry.file or 'built-in'}, "
        f"home z {geometry.home.position[2] * 1000:.1f} mm, {_tokens(cfg)})"
    )
    for line in (*access.warnings, *access.notes):
        print(f"{args.file}: note: {line}")
    return 0


def _tokens(cfg: DaemonConfig) -> str:
    """Which scopes have a token, as check-config reports them (a credential counts: read at start)."""
    http = cfg.http
    scopes = [name for name, prefix in (("command", "token"), ("observe", "observe_token"))
              if any(getattr(http, f"{prefix}{suffix}") for suffix in ("", "_file", "_env", "_credential"))]
    return f"tokens: {' and '.join(scopes)}" if scopes else "no token: open to whoever reaches it"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hexapod", description="Control daemon for 6-RSS rotary parallel robots.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_serve(sub)
    sim_cli.add_parser(sub)
    sub.choices["sim"].set_defaults(func=sim_cli.run)
    sim_cli.add_proxy_parser(sub)
    sub.choices["proxy"].set_defaults(func=sim_cli.run_proxy)
    _add_check_config(sub)
    calibrate_cli.add_parser(sub)
    for name in client.add_parsers(sub):  # state, and a subcommand per declared command (service.commands)
        sub.choices[name].set_defaults(func=client.run)
    bus.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    result: int = args.func(args)
    return result


if __name__ == "__main__":
    sys.exit(main())
