"""Where the control core runs: the caller's event loop, or a thread of its own with its own event loop, at
SCHED_FIFO if allowed and pinned to a CPU if asked. Nothing here knows what the core does.

The core's own loop is uvloop's (libuv, written in C) unless asked otherwise: the core's loop turns once per STATE,
and asyncio's selector loop, written in Python, cost more per turn than the tick's own work once that was trimmed
(a process answering a 27-byte frame at 500 Hz over loopback TCP: 23-28 µs of CPU per frame with blocking reads,
37-40 with uvloop, 83-111 with asyncio's default loop). The core uses no timer finer than a millisecond, libuv's
resolution.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import functools
import logging
import os
import threading
from collections.abc import Callable

from service.threads import LoopThread

__all__ = ["EVENT_LOOPS", "CoreRunner", "new_event_loop", "pin_thread"]

EVENT_LOOPS = ("uvloop", "asyncio")

log = logging.getLogger("service.controller")


def pin_thread(cpu: int, what: str) -> bool:
    """Pin the calling thread (alone) to `cpu`; False, with a warning naming `what`, if this process may not."""
    try:
        os.sched_setaffinity(0, {cpu})  # 0: the calling thread, on Linux
    except (OSError, ValueError) as exc:
        log.warning("%s is not pinned: CPU %d refused (%s); this process may use CPUs %s", what, cpu, exc,
                    sorted(os.sched_getaffinity(0)))
        return False
    return True


def new_event_loop(kind: str) -> asyncio.AbstractEventLoop:
    """A new event loop of `kind` (one of `EVENT_LOOPS`); uvloop where it cannot be imported: asyncio's, with a
    warning."""
    if kind == "uvloop":
        try:
            import uvloop
        except ImportError as exc:
            log.warning("uvloop is not available (%s): the control core runs on asyncio's own event loop", exc)
        else:
            return uvloop.new_event_loop()
    elif kind != "asyncio":
        raise ValueError(f"event loop must be one of {', '.join(EVENT_LOOPS)}, not {kind!r}")
    return asyncio.new_event_loop()


def _like_the_process(cpus: frozenset[int]) -> None:
    """A worker thread's initializer: normal scheduling on `cpus`, whatever the core's thread that starts it has."""
    with contextlib.suppress(OSError):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    with contextlib.suppress(OSError):
        os.sched_setaffinity(0, cpus)


class CoreRunner:
    """Hosts the core: `start` runs `main(loop)` on the chosen loop; `stop` ends the thread (if any)."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.loop: asyncio.AbstractEventLoop | None = None
        self._thread: LoopThread | None = None

    @property
    def thread(self) -> threading.Thread | None:
        """The core's own thread (None when it runs on the caller's loop), still there once it ended."""
        return None if self._thread is None else self._thread.thread

    def start_here(self, main: Callable[[asyncio.AbstractEventLoop], None]) -> None:
        self.loop = asyncio.get_running_loop()
        main(self.loop)

    def start_thread(self, main: Callable[[asyncio.AbstractEventLoop], None], *, fifo_priority: int | None = None,
                     cpu: int | None = None, event_loop: str = "uvloop") -> None:
        """A thread with its own loop, returning once `main(loop)` has run there. `fifo_priority`: SCHED_FIFO for
        that thread alone (without CAP_SYS_NICE: a warning, and normal priority); `cpu`: pin that thread to one CPU
        (one this process may not use: a warning); `event_loop`: which loop (see `new_event_loop`).

        Raises:
            ValueError: an unknown `event_loop`.
            BaseException: whatever `main` raised, here rather than on the thread, which has ended by then.
        """
        every_cpu = frozenset(os.sched_getaffinity(0))

        def run(ready: Callable[[], None]) -> None:
            if cpu is not None:
                pin_thread(cpu, "the control core")
            if fifo_priority is not None:
                try:
                    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo_priority))  # this thread only
                except OSError as exc:
                    log.warning("control core stays at normal priority: SCHED_FIFO %d refused: %s",
                                fifo_priority, exc)
            loop = new_event_loop(event_loop)
            try:
                asyncio.set_event_loop(loop)
                if fifo_priority is not None or cpu is not None:
                    # Threads inherit their creator's policy and CPUs: without this, the executor that plans goals
                    # (and opens serial ports) would run at real-time priority too, where a long plan could starve
                    # everything else, and on the core's one CPU.
                    loop.set_default_executor(concurrent.futures.ThreadPoolExecutor(
                        max_workers=2, thread_name_prefix=f"{self.name}-worker",
                        initializer=functools.partial(_like_the_process, every_cpu)))
                self.loop = loop
                main(loop)
                ready()
                try:
                    loop.run_forever()
                except BaseException:
                    # Nobody waits on this thread to hear of it, and the controller only sees that it is gone.
                    log.exception("the control core's event loop failed")
                    raise
            finally:
                try:
                    loop.run_until_complete(loop.shutdown_default_executor())
                finally:
                    loop.close()

        def wake() -> None:
            # self.loop is set before the thread is ready, and a stop scheduled before run_forever still ends it.
            loop = self.loop
            if loop is not None:
                with contextlib.suppress(RuntimeError):  # closed: the thread has ended already
                    loop.call_soon_threadsafe(loop.stop)

        self._thread = LoopThread(f"{self.name}-core", run, wake=wake)
        try:
            self._thread.start()
        except BaseException:
            self.loop = None  # closed: nothing may be handed to it
            raise

    @property
    def alive(self) -> bool:
        return self._thread is None or self._thread.alive

    def on_core_loop(self) -> bool:
        try:
            return self.loop is asyncio.get_running_loop()
        except RuntimeError:
            return False

    async def stop(self) -> None:
        if self._thread is not None:
            await asyncio.to_thread(self._thread.stop)
