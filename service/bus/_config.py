"""Zenoh session configuration and key names, checked before Zenoh sees them so errors name the field."""

from __future__ import annotations

import json
import re
from collections.abc import Sequence

import zenoh

from service import config_defaults as defaults
from service.bus._errors import BusConfigError, InvalidRobotName, SessionOpenError

__all__ = [
    "DEFAULT_ENDPOINT",
    "MODES",
    "check_robot_name",
    "events_key",
    "open_session",
    "state_key",
    "zenoh_config",
]

DEFAULT_ENDPOINT = defaults.Zenoh().listen[0]  # an unconfigured daemon listens here
MODES = ("peer", "client", "router")

# Same rule as service.config's `robot` key: a name without '/', '*', '$' or '?' stays one key segment, so one
# daemon's keys can never match another's.
_ROBOT_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")
# <protocol>/<address>[?<metadata>][#<config>], as Zenoh documents its endpoints.
_ENDPOINT = re.compile(r"(?P<proto>[a-z][a-z0-9+-]*)/(?P<address>[^?#\s]+)(?:\?[^#\s]*)?(?:#\S*)?")
# For IP transports the address ends in :port; Zenoh only finds a bad port when it opens the session.
_IP_PROTOCOLS = frozenset({"tcp", "udp", "tls", "quic", "ws"})


def check_robot_name(name: object) -> str:
    """Return `name` if it is a valid robot name (1-64 letters, digits, '-' or '_').

    Raises:
        InvalidRobotName: otherwise (a ValueError; field ``robot``).
    """
    if not isinstance(name, str) or not _ROBOT_NAME.fullmatch(name):
        raise InvalidRobotName(name)
    return name


def state_key(robot: str) -> str:
    """``hexapod/<robot>/state``: the per-tick samples and the queryable for the latest state."""
    return f"hexapod/{check_robot_name(robot)}/state"


def events_key(robot: str) -> str:
    """``hexapod/<robot>/events``: mode changes, faults, goals accepted and finished."""
    return f"hexapod/{check_robot_name(robot)}/events"


def _check_endpoint(field: str, endpoint: object) -> str:
    if not isinstance(endpoint, str):
        raise BusConfigError(field, f"endpoint must be a string, not {type(endpoint).__name__}")
    m = _ENDPOINT.fullmatch(endpoint)
    if m is None:
        raise BusConfigError(field, f"{endpoint!r} is not <protocol>/<address>, e.g. {DEFAULT_ENDPOINT}")
    if m["proto"] in _IP_PROTOCOLS:
        _, sep, port = m["address"].rpartition(":")
        if not sep or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise BusConfigError(field, f"{endpoint!r} needs a port 0-65535, e.g. {DEFAULT_ENDPOINT}")
    return endpoint


def _check_endpoints(field: str, endpoints: Sequence[str]) -> list[str]:
    # A bare string is a Sequence too; taking it letter by letter would give baffling per-letter errors.
    if isinstance(endpoints, str):
        raise BusConfigError(field, f"expected a list of endpoints, got the string {endpoints!r}")
    return [_check_endpoint(f"{field}[{i}]", e) for i, e in enumerate(endpoints)]


def zenoh_config(
    *,
    mode: str = "peer",
    listen: Sequence[str] = (DEFAULT_ENDPOINT,),
    connect: Sequence[str] = (),
    multicast_scouting: bool = False,
) -> zenoh.Config:
    """Build the Zenoh session configuration the daemon and `hexapod watch` use.

    Args:
        mode: ``peer``, ``client`` or ``router``.
        listen: endpoints to listen on, e.g. ``tcp/127.0.0.1:7447``; empty listens nowhere.
        connect: endpoints to connect to (another daemon, a router).
        multicast_scouting: off by default so a daemon only meets the endpoints it is told about.

    Returns:
        A fresh `zenoh.Config` (a config is consumed by `zenoh.open`, so build one per session).

    Raises:
        BusConfigError: a ValueError whose `.field` names the bad setting (``mode``, ``listen[0]``...).
    """
    if mode not in MODES:
        raise BusConfigError("mode", f"{mode!r} is not one of {', '.join(MODES)}")
    listen_eps = _check_endpoints("listen", listen)
    connect_eps = _check_endpoints("connect", connect)
    if not isinstance(multicast_scouting, bool):
        raise BusConfigError("multicast_scouting", f"expected true or false, got {multicast_scouting!r}")
    config = zenoh.Config()
    settings = {
        "mode": mode,
        "listen/endpoints": listen_eps,
        "connect/endpoints": connect_eps,
        "scouting/multicast/enabled": multicast_scouting,
    }
    for key, value in settings.items():
        try:
            config.insert_json5(key, json.dumps(value))
        except zenoh.ZError as exc:
            # Our own checks are looser than Zenoh's parser; keep its reason but name our field.
            field = key.split("/")[0]
            raise BusConfigError(field, str(exc)) from exc
    return config


def open_session(config: zenoh.Config) -> zenoh.Session:
    """`zenoh.open` with its error translated (a listen port already in use is the usual cause).

    Raises:
        SessionOpenError: Zenoh could not open the session.
    """
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        raise SessionOpenError(f"cannot open the Zenoh session: {exc}") from exc
