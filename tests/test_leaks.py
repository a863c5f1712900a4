"""The suite's leak checks catch what they are for: a task left pending, a timer left scheduled.

`leftover_tasks_and_timers` is tested on loops made here; the fixture that applies it to every async test is
tested by running small test files in a pytest of their own (pytester) with this suite's conftest.
"""

from __future__ import annotations

import asyncio
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.conftest import leftover_tasks_and_timers

CONFTEST = Path(__file__).with_name("conftest.py")


@pytest.fixture
def loop() -> Iterator[asyncio.AbstractEventLoop]:
    """A loop of the test's own, not running: the check must work on it as on the one pytest-asyncio runs."""
    new = asyncio.new_event_loop()
    yield new
    for task in asyncio.all_tasks(new):
        task.cancel()
    new.run_until_complete(asyncio.sleep(0))
    new.close()


async def forever() -> None:
    await asyncio.Event().wait()


def never_called() -> None:
    raise AssertionError("the timer was meant to stay scheduled")


def test_a_pending_task_is_reported_by_name_and_coroutine(loop: asyncio.AbstractEventLoop) -> None:
    loop.create_task(forever(), name="left-behind")
    left = leftover_tasks_and_timers(loop)
    assert len(left) == 1
    assert "left-behind" in left[0] and "forever" in left[0]


def test_a_scheduled_timer_is_reported_by_its_callback(loop: asyncio.AbstractEventLoop) -> None:
    loop.call_later(3600.0, never_called)
    left = leftover_tasks_and_timers(loop)
    assert len(left) == 1
    assert left[0].startswith("timer") and "never_called" in left[0]


def test_done_tasks_cancelled_timers_and_ignored_tasks_are_not_leftovers(loop: asyncio.AbstractEventLoop) -> None:
    done = loop.create_task(asyncio.sleep(0))
    loop.run_until_complete(done)
    loop.call_later(3600.0, never_called).cancel()
    mine = loop.create_task(forever())
    assert leftover_tasks_and_timers(loop, ignore=(mine,)) == []
    assert len(leftover_tasks_and_timers(loop)) == 1


def test_a_task_asleep_is_reported_with_its_timer(loop: asyncio.AbstractEventLoop) -> None:
    # A task in asyncio.sleep is suspended on a timer: both are left, both are named.
    task = loop.create_task(asyncio.sleep(3600.0), name="sleeper")
    loop.run_until_complete(asyncio.sleep(0))  # let it start and schedule its wake-up
    left = leftover_tasks_and_timers(loop)
    assert [line.split()[0] for line in left] == ["task", "timer"], left
    assert "sleeper" in left[0]
    task.cancel()
    loop.run_until_complete(asyncio.gather(task, return_exceptions=True))
    assert leftover_tasks_and_timers(loop) == []


LEAKING_TESTS = '''
import asyncio

import pytest


@pytest.fixture
async def tidy():
    task = asyncio.create_task(asyncio.Event().wait(), name="fixture-task")
    yield
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)


async def test_leaks_a_task():
    asyncio.create_task(asyncio.Event().wait(), name="orphan-task")


async def test_leaks_a_timer():
    asyncio.get_running_loop().call_later(3600.0, print, "orphan-timer")


async def test_cleans_up(tidy):
    timer = asyncio.get_running_loop().call_later(3600.0, print)
    timer.cancel()
    task = asyncio.create_task(asyncio.sleep(3600.0))
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)


def test_sync_tests_are_not_checked():
    loop = asyncio.new_event_loop()
    loop.call_later(3600.0, print)
    loop.close()
'''


def test_the_fixture_fails_an_async_test_that_leaks_naming_what(pytester: pytest.Pytester) -> None:
    pytester.makeconftest(CONFTEST.read_text())
    pytester.makeini('[pytest]\nasyncio_mode = auto\nasyncio_default_fixture_loop_scope = function\n')
    pytester.makepyfile(test_leaky=LEAKING_TESTS)
    result = pytester.runpytest_subprocess("-p", "no:randomly", "-p", "no:cacheprovider")
    # A test whose body passes and whose teardown fails counts once in each.
    result.assert_outcomes(passed=4, errors=2)
    output = result.stdout.str()
    errors = {line.split()[1] for line in output.splitlines() if line.startswith("ERROR test_leaky.py::")}
    assert errors == {"test_leaky.py::test_leaks_a_task", "test_leaky.py::test_leaks_a_timer"}, output
    assert "orphan-task" in output and "orphan-timer" in output
    # The fixture's own task, cancelled and awaited at its teardown, is not reported.
    assert "fixture-task" not in output
