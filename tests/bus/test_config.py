"""zenoh_config and the key names: every bad setting is refused with an error that names it."""

from __future__ import annotations

import json

import pytest

from service.bus import (
    BusConfigError,
    InvalidRobotName,
    SessionOpenError,
    events_key,
    open_session,
    state_key,
    zenoh_config,
)
from tests.net import endpoint, free_port


def test_defaults_are_peer_on_loopback_7447_without_multicast() -> None:
    c = zenoh_config()
    assert json.loads(c.get_json("mode")) == "peer"
    assert json.loads(c.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(c.get_json("connect/endpoints")) == []
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False


def test_settings_reach_the_zenoh_config() -> None:
    c = zenoh_config(mode="client", listen=(), connect=("tcp/127.0.0.1:9000", "tcp/[::1]:9001"),
                     multicast_scouting=True)
    assert json.loads(c.get_json("mode")) == "client"
    assert json.loads(c.get_json("listen/endpoints")) == []
    assert json.loads(c.get_json("connect/endpoints")) == ["tcp/127.0.0.1:9000", "tcp/[::1]:9001"]
    assert json.loads(c.get_json("scouting/multicast/enabled")) is True


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"mode": "peerx"}, "mode"),
        ({"mode": "PEER"}, "mode"),
        ({"listen": ("foo",)}, "listen[0]"),
        ({"listen": ("tcp/127.0.0.1:7447", "tcp/127.0.0.1")}, "listen[1]"),
        ({"listen": ("tcp/127.0.0.1:notaport",)}, "listen[0]"),
        ({"listen": ("tcp/127.0.0.1:70000",)}, "listen[0]"),
        ({"connect": ("127.0.0.1:7447",)}, "connect[0]"),
        ({"connect": ("tcp/",)}, "connect[0]"),
        ({"connect": "tcp/127.0.0.1:7447"}, "connect"),
        ({"connect": (7447,)}, "connect[0]"),
        ({"multicast_scouting": "no"}, "multicast_scouting"),
    ],
)
def test_bad_setting_is_refused_naming_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(BusConfigError) as info:
        zenoh_config(**kwargs)  # type: ignore[arg-type]
    assert isinstance(info.value, ValueError)
    assert info.value.field == field
    assert str(info.value).startswith(f"zenoh {field}:")


def test_a_protocol_zenoh_does_not_know_is_refused_when_the_session_opens() -> None:
    # Our check only knows the endpoint shape; which transports exist is Zenoh's to say.
    with pytest.raises(SessionOpenError):
        open_session(zenoh_config(listen=("bogus/127.0.0.1:1",)))


def test_a_listen_port_in_use_is_a_session_open_error() -> None:
    ep = endpoint(free_port())
    first = open_session(zenoh_config(listen=(ep,)))
    try:
        with pytest.raises(SessionOpenError, match="in use"):
            open_session(zenoh_config(listen=(ep,)))
    finally:
        first.close()


def test_keys_are_namespaced_by_robot() -> None:
    assert state_key("arm-1_B") == "hexapod/arm-1_B/state"
    assert events_key("arm-1_B") == "hexapod/arm-1_B/events"
    with pytest.raises(InvalidRobotName):
        state_key("a/b")
