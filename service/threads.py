"""A loop on a daemon thread of its own: started once it is ready, stopped with a bounded wait.

The simulator's device thread, the fault proxy's relay and the control core's event loop each run one loop on a
thread of their own; this is the part they share. Starting waits until the loop says it is ready, so that an
exception raised while it sets itself up (an unknown event loop, a setup callback that fails) is raised in the
caller's thread, where someone is there to handle it, instead of being printed by `threading.excepthook` on a thread
nobody waits for while the caller waits forever. Stopping asks, wakes the loop out of whatever it waits in, and
waits a bounded time: a loop that will not stop is a warning naming its thread, not a caller hung in `join()`.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

__all__ = ["LoopThread"]

log = logging.getLogger("service.threads")

# A loop asked to stop finishes the round it is in; none of ours has a round anywhere near this long.
STOP_TIMEOUT_S = 5.0


class LoopThread:
    """One loop on a named daemon thread; `start` and `stop` from one owning thread at a time.

    Daemon, so that a loop that would not stop cannot keep the process alive after its owner gave up on it.

    Args:
        name: the thread's name, as warnings, `threading.enumerate()` and py-spy show it.
        body: what runs on the thread: set the loop up, call its argument once ready, then loop until `stopping`
            is set (or until `wake` makes it return). An exception it raises before it is ready is raised by
            `start`; one raised after is kept in `error`, for the owner to report in its own terms.
        wake: called by `stop` after `stopping` is set, from the stopping thread, to get the loop out of whatever it
            waits in (a byte on a wake-up pipe, ``loop.call_soon_threadsafe(loop.stop)``). May run after the body
            returned, so it must not fail then.
        stop_timeout_s: how long `stop` waits for the thread to end.
    """

    def __init__(
        self,
        name: str,
        body: Callable[[Callable[[], None]], None],
        *,
        wake: Callable[[], None] | None = None,
        stop_timeout_s: float = STOP_TIMEOUT_S,
    ) -> None:
        self.name = name
        self.stopping = threading.Event()
        self._body = body
        self._wake = wake
        self._stop_timeout_s = stop_timeout_s
        self._thread: threading.Thread | None = None
        self._started = False
        self._ready = threading.Event()
        self._start_error: BaseException | None = None
        self._error: BaseException | None = None

    @property
    def thread(self) -> threading.Thread | None:
        """The thread of the last `start` (None before the first), still there after it ended."""
        return self._thread

    @property
    def started(self) -> bool:
        """True from `start` (unless it raised) until a `stop` that saw the thread end."""
        return self._started

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def error(self) -> BaseException | None:
        """What ended the body after it was ready, if an exception did (None otherwise, and before that)."""
        return self._error

    def start(self) -> None:
        """Start the thread and return once its body called ready (or returned).

        Raises:
            RuntimeError: already started, and not stopped since.
            BaseException: whatever the body raised before it was ready; the thread has ended by then.
        """
        if self._started:
            raise RuntimeError(f"thread {self.name} already started")
        self.stopping.clear()
        self._ready.clear()
        self._start_error = self._error = None
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        # Before the thread runs: a body may hand itself to code that stops it as soon as it is ready.
        self._started = True
        try:
            self._thread.start()
        except BaseException:
            self._started = False
            raise
        self._ready.wait()
        if self._start_error is not None:
            error, self._start_error = self._start_error, None
            self._thread.join()  # it is on its way out: nothing runs after the body in _run
            self._started = False
            raise error

    def stop(self, timeout_s: float | None = None) -> bool:
        """Ask the loop to stop, wake it and wait for its thread to end. Safe before `start` and twice.

        Args:
            timeout_s: how long to wait (default: the constructor's `stop_timeout_s`).

        Returns:
            True if the thread has ended (or never ran). False if it was still running after `timeout_s`, with a
            warning naming it; `started` stays True then, so that a later `stop` tries again. Also False when
            called from the loop's own thread, which cannot wait for itself: it stops once its body returns.
        """
        thread = self._thread
        if thread is None or not self._started:
            return True
        self.stopping.set()
        if self._wake is not None:
            self._wake()
        if thread is threading.current_thread():
            return False
        timeout = self._stop_timeout_s if timeout_s is None else timeout_s
        thread.join(timeout)
        if thread.is_alive():
            log.warning("thread %s did not stop within %.3g s; it is left running (a daemon thread, it ends with "
                        "the process at the latest)", self.name, timeout)
            return False
        self._started = False
        return True

    def _run(self) -> None:
        try:
            self._body(self._ready.set)
        except BaseException as exc:  # raised in the owner's thread (start) or kept for it (error), not printed
            if self._ready.is_set():
                self._error = exc
            else:
                self._start_error = exc
        finally:
            self._ready.set()  # a body that returned without calling ready must not leave start() waiting
