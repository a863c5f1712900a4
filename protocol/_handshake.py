"""The version handshake rule, as a pure function both the daemon and the simulator use."""

from __future__ import annotations

from protocol._errors import VersionMismatch
from protocol._messages import PROTOCOL_VERSION, HelloReply

__all__ = ["check_hello_reply", "versions_compatible"]


def versions_compatible(local: tuple[int, int], remote: tuple[int, int]) -> bool:
    """True when two protocol versions may talk: the majors are equal (minors only add features)."""
    return local[0] == remote[0]


def check_hello_reply(reply: HelloReply, local: tuple[int, int] = PROTOCOL_VERSION) -> None:
    """Accept the MCU's HELLO reply or refuse to run.

    Raises:
        VersionMismatch: the MCU's protocol major differs from ours; the message names both versions and
            which side to update (the older one).
    """
    remote = (reply.major, reply.minor)
    if not versions_compatible(local, remote):
        error = VersionMismatch(local, remote)
        if remote[0] < local[0]:
            advice = f"update the MCU's firmware to one of protocol {local[0]}.x (firmware/, docs/firmware.md)"
        else:
            advice = f"update hexapod on the host to a release that speaks protocol {remote[0]}.x"
        error.args = (f"{error}: {advice}",)
        raise error
