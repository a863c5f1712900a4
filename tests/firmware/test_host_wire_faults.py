"""The link-fault cases of tests/e2e/test_wire_faults.py, with the C firmware's host build in place of `hexapod sim`.

The same test function and cases run; only the device behind the fault proxy changes (`sim_address` below).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from tests.deploy.test_serve import serve as serve  # the fixture, under its own name for pytest
from tests.e2e.test_wire_faults import (
    test_a_goal_through_a_damaged_wire_arrives_or_faults_never_arrives_elsewhere as test_host_firmware_through_a_damaged_wire,  # noqa: E501
)

__all__ = ["serve", "test_host_firmware_through_a_damaged_wire"]


@pytest.fixture
def sim_address(host_firmware: Callable[..., tuple[str, int]]) -> Iterator[tuple[str, int]]:
    """The host firmware, listening on 127.0.0.1, instead of the Python simulator."""
    yield host_firmware("--seed", "3")
