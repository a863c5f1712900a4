"""`LoopThread`, the thread under the simulator, the fault proxy and the control core: start, stop, and failures."""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections.abc import Callable, Iterator

import pytest

from service.core.runner import CoreRunner
from service.threads import LoopThread

WAIT_S = 10.0  # a bound on what should take milliseconds, so that a broken helper fails instead of hanging


@pytest.fixture
def excepthook_calls(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[threading.ExceptHookArgs]]:
    """What reached `threading.excepthook`: an exception the helper should have handed over, printed instead."""
    calls: list[threading.ExceptHookArgs] = []
    monkeypatch.setattr(threading, "excepthook", calls.append)
    yield calls


class Waiter:
    """A loop that waits to be woken: it can only stop if `stop` both asks and wakes it."""

    def __init__(self) -> None:
        self.woken = threading.Event()
        self.wakes = 0
        self.rounds = 0
        self.thread = LoopThread("test-waiter", self.body, wake=self.wake, stop_timeout_s=WAIT_S)

    def body(self, ready: Callable[[], None]) -> None:
        ready()
        while not self.thread.stopping.is_set():
            self.woken.wait()
            self.woken.clear()
            self.rounds += 1

    def wake(self) -> None:
        self.wakes += 1
        self.woken.set()


def test_start_returns_once_the_loop_is_ready_and_stop_joins_it() -> None:
    set_up: list[str] = []

    def body(ready: Callable[[], None]) -> None:
        time.sleep(0.02)  # a setup that takes a moment: start must not return before it is done
        set_up.append(threading.current_thread().name)
        ready()
        thread.stopping.wait()

    thread = LoopThread("test-ready", body, wake=lambda: None)
    thread.start()
    assert set_up == ["test-ready"]
    assert thread.alive and thread.started
    running = thread.thread
    assert running is not None and running.daemon and running in threading.enumerate()

    assert thread.stop(WAIT_S)
    assert not thread.alive and not thread.started
    assert not running.is_alive() and running not in threading.enumerate()


def test_stop_asks_and_wakes_the_loop() -> None:
    w = Waiter()
    w.thread.start()
    w.woken.set()  # one round of work, not a stop: the loop goes on
    assert w.thread.stop()
    assert w.wakes == 1 and w.rounds >= 1
    assert w.thread.stopping.is_set()


def test_stop_before_start_and_twice_is_fine() -> None:
    w = Waiter()
    assert w.thread.stop()
    assert w.wakes == 0  # nothing to wake
    w.thread.start()
    assert w.thread.stop()
    assert w.thread.stop()
    assert w.wakes == 1


def test_a_start_that_fails_raises_in_the_caller_and_leaves_no_thread(
    excepthook_calls: list[threading.ExceptHookArgs],
) -> None:
    def body(ready: Callable[[], None]) -> None:
        raise OSError("no such port")

    thread = LoopThread("test-failing-start", body)
    with pytest.raises(OSError, match="no such port"):
        thread.start()
    assert thread.thread is not None and not thread.thread.is_alive()
    assert not thread.started and not thread.alive
    assert excepthook_calls == []
    assert thread.stop()  # nothing to stop


def test_a_body_that_ends_without_saying_ready_does_not_hang_start() -> None:
    thread = LoopThread("test-no-ready", lambda ready: None)
    thread.start()
    assert thread.thread is not None
    thread.thread.join(WAIT_S)
    assert not thread.alive and thread.error is None
    assert thread.stop()


def test_an_exception_after_ready_is_kept_for_the_owner_and_not_printed(
    excepthook_calls: list[threading.ExceptHookArgs],
) -> None:
    def body(ready: Callable[[], None]) -> None:
        ready()
        raise RuntimeError("lost the device")

    thread = LoopThread("test-crash", body)
    thread.start()
    assert thread.thread is not None
    thread.thread.join(WAIT_S)
    assert not thread.alive
    assert isinstance(thread.error, RuntimeError) and str(thread.error) == "lost the device"
    assert excepthook_calls == []
    assert thread.stop()


def test_a_loop_that_will_not_stop_is_reported_by_name(caplog: pytest.LogCaptureFixture) -> None:
    release = threading.Event()

    def body(ready: Callable[[], None]) -> None:
        ready()
        release.wait(WAIT_S)  # deaf to stopping: what a loop stuck in a blocking call looks like

    thread = LoopThread("test-stuck", body)
    thread.start()
    try:
        with caplog.at_level(logging.WARNING, logger="service.threads"):
            assert not thread.stop(timeout_s=0.05)
        assert [r.levelno for r in caplog.records] == [logging.WARNING]
        assert "test-stuck" in caplog.records[0].getMessage()
        assert "did not stop" in caplog.records[0].getMessage()
        assert thread.alive and thread.started  # still ours: a later stop tries again
        with pytest.raises(RuntimeError, match="already started"):
            thread.start()
    finally:
        release.set()
    assert thread.stop(WAIT_S)
    assert not thread.alive and not thread.started


def test_start_twice_is_refused_and_after_a_stop_it_starts_afresh() -> None:
    w = Waiter()
    w.thread.start()
    first = w.thread.thread
    with pytest.raises(RuntimeError, match="test-waiter already started"):
        w.thread.start()
    assert w.thread.stop()
    w.thread.start()
    assert w.thread.thread is not first and w.thread.alive
    assert not w.thread.stopping.is_set()
    assert w.thread.stop()


def test_a_stop_from_the_loops_own_thread_does_not_wait_for_itself() -> None:
    answers: list[bool] = []

    def body(ready: Callable[[], None]) -> None:
        ready()
        answers.append(thread.stop())
        assert thread.stopping.is_set()

    thread = LoopThread("test-self-stop", body, stop_timeout_s=WAIT_S)
    thread.start()
    assert thread.thread is not None
    thread.thread.join(WAIT_S)
    assert answers == [False]
    assert thread.error is None
    assert thread.stop()


# --- the control core's runner, on it -------------------------------------------------------------------------


async def test_the_cores_thread_runs_main_on_its_own_loop_and_stops() -> None:
    runner = CoreRunner("test")
    ran_on: list[str] = []

    def main(loop: asyncio.AbstractEventLoop) -> None:
        ran_on.append(threading.current_thread().name)
        assert asyncio.get_event_loop() is loop

    runner.start_thread(main, event_loop="asyncio")
    assert ran_on == ["test-core"]
    assert runner.alive and runner.thread is not None and runner.thread.name == "test-core"
    assert runner.loop is not None and runner.loop is not asyncio.get_running_loop()
    assert not runner.on_core_loop()
    await runner.stop()
    assert not runner.alive and runner.loop.is_closed()
    await runner.stop()


async def test_a_core_whose_main_fails_raises_in_start_thread_instead_of_hanging(
    excepthook_calls: list[threading.ExceptHookArgs],
) -> None:
    runner = CoreRunner("test")

    def main(loop: asyncio.AbstractEventLoop) -> None:
        raise RuntimeError("the link cannot be set up")

    with pytest.raises(RuntimeError, match="cannot be set up"):
        runner.start_thread(main, event_loop="asyncio")
    assert runner.loop is None and not runner.alive
    assert excepthook_calls == []
    await runner.stop()

    with pytest.raises(ValueError, match="event loop must be one of"):
        runner.start_thread(main, event_loop="tokio")
