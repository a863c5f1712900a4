"""Suite-wide fixtures."""

from __future__ import annotations

import asyncio
import gc
import threading
import time
from collections.abc import AsyncIterator, Collection, Iterator
from typing import Any

import pytest
from hypothesis import settings
from pytest_asyncio import is_async_test

# pytester runs a test file in a pytest of its own: tests/test_leaks.py uses it to check that the fixtures here
# fail a test that leaks.
pytest_plugins = ("pytester",)

# No hypothesis deadline anywhere: a per-example time limit is a timed assertion, and on these shared 2-core
# machines an example that takes 263 ms instead of 200 says nothing about the code (seen in test_metrics).
settings.register_profile("hexapod", deadline=None)
settings.load_profile("hexapod")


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


def leftover_tasks_and_timers(
    loop: asyncio.AbstractEventLoop, *, ignore: Collection[asyncio.Task[Any]] = ()
) -> list[str]:
    """What a test left behind on ``loop``: its tasks not yet done and its timers not cancelled, described.

    A timer is a ``loop.call_later``/``call_at`` handle (``asyncio.sleep``, ``wait_for`` timeouts, a retry
    scheduled by a reconnect loop); a cancelled one stays in the loop's heap until its time comes, so only the
    ones not cancelled count. The loop need not be running.

    Args:
        loop: the event loop to inspect.
        ignore: tasks that are expected to be pending (the caller's own).

    Returns:
        One line per task (name, coroutine, where it is suspended) and per timer (its handle), empty if none.
    """
    left = sorted(_describe_task(task) for task in asyncio.all_tasks(loop) if task not in ignore)
    # asyncio keeps the timers in BaseEventLoop._scheduled, a heap with no public accessor; aioesphomeapi's and
    # Home Assistant's test suites read it the same way.
    scheduled: list[asyncio.TimerHandle] = getattr(loop, "_scheduled", [])
    left += [f"timer {handle!r}" for handle in sorted(scheduled, key=asyncio.TimerHandle.when)
             if not handle.cancelled()]
    return left


def _coroutine_name(task: asyncio.Task[Any]) -> str:
    coro = task.get_coro()
    return str(getattr(coro, "__qualname__", repr(coro)))


def _describe_task(task: asyncio.Task[Any]) -> str:
    name = _coroutine_name(task)
    frames = task.get_stack(limit=1)
    where = f" at {frames[0].f_code.co_filename}:{frames[0].f_lineno}" if frames else ""
    state = " (cancelling)" if task.cancelling() else ""
    return f"task {task.get_name()} {name}{where}{state}"


def _runs_on_a_function_loop(item: pytest.Item) -> bool:
    """Whether ``item`` is an async test on a loop of its own (function loop scope), the only loop that is the
    test's alone: a module- or session-scoped loop legitimately keeps tasks across tests."""
    if not is_async_test(item):
        return False
    marker = item.get_closest_marker("asyncio")
    scope = (marker.kwargs.get("loop_scope") if marker is not None else None) or item.config.getini(
        "asyncio_default_test_loop_scope")
    return bool(scope == "function")


@pytest.fixture(autouse=True)
def no_leftover_tasks(request: pytest.FixtureRequest, no_leftover_threads: None) -> None:
    """Fail an async test that leaves tasks pending or timers scheduled on its event loop at teardown.

    The check is an async fixture (`_loop_leftovers`) so that it runs on the test's loop; requested from here,
    first among the test's fixtures, it is torn down after all of them (an async fixture that cancels and
    awaits its tasks has done so) and before pytest-asyncio closes the loop, which would cancel what is left.
    It depends on `no_leftover_threads` so that the loop, and the executor thread it may have started for
    ``run_in_executor``, are gone before the thread check looks.
    """
    if _runs_on_a_function_loop(request.node):
        request.getfixturevalue("_loop_leftovers")


@pytest.fixture
async def _loop_leftovers() -> AsyncIterator[None]:
    yield
    current = asyncio.current_task()  # this teardown runs as a task of its own
    left = leftover_tasks_and_timers(asyncio.get_running_loop(), ignore=() if current is None else (current,))
    assert not left, "test left on its event loop:\n  " + "\n  ".join(left)
