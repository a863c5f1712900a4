"""The refusal of an MCU of another major says which side to update."""

from __future__ import annotations

import pytest

from protocol import PROTOCOL_VERSION, HelloReply, VersionMismatch, check_hello_reply


@pytest.mark.parametrize(
    ("mcu_major", "update"),
    [(PROTOCOL_VERSION[0] - 1, "update the MCU's firmware"), (PROTOCOL_VERSION[0] + 1, "update hexapod on the host")],
)
def test_a_major_mismatch_names_both_versions_and_the_side_to_update(mcu_major: int, update: str) -> None:
    with pytest.raises(VersionMismatch) as caught:
        check_hello_reply(HelloReply(mcu_major, 7, (0, 1, 0), 12, 6))
    text = str(caught.value)
    assert update in text
    assert f"{PROTOCOL_VERSION[0]}.{PROTOCOL_VERSION[1]}" in text and f"{mcu_major}.7" in text
    assert caught.value.remote == (mcu_major, 7)


def test_a_newer_minor_is_accepted() -> None:
    check_hello_reply(HelloReply(PROTOCOL_VERSION[0], PROTOCOL_VERSION[1] + 1, (0, 1, 0), 12, 6))
