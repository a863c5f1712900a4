"""Suite-wide fixtures."""

from __future__ import annotations

import gc
import threading
import time
from collections.abc import Iterator

import pytest


def pytest_collection_finish(session: pytest.Session) -> None:
    """Freeze what the collection imported, as the daemon does after start-up (`service.daemon._freeze_heap`).

    Simulated MCUs and in-process controllers run in this process. A full garbage collection of the ~200 000
    objects the suite's imports leave takes ~220 ms here, longer than the MCU watchdog (100 ms) or the stale-MCU
    timeout (50 ms) of the tests that use them: when one landed mid-test, a simulator stopped sending STATEs or a
    controller stopped sending SETPOINTs for that long, and a fault latched that the test did not cause.
    """
    gc.collect()
    gc.freeze()


@pytest.fixture(autouse=True)
def no_leftover_threads() -> Iterator[None]:
    """Fail a test that leaves a Python thread running (a simulator timer, a reader) behind it."""
    before = set(threading.enumerate())
    yield
    deadline = time.monotonic() + 2.0
    while True:
        left = [t for t in threading.enumerate() if t not in before and t.is_alive()]
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    assert not left, f"test left threads running: {[t.name for t in left]}"
