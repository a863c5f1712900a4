"""Logging for the daemon: one line per event on stderr, as text or JSON, with repeated warnings rate-limited.

Under systemd, stderr goes to the journal, which stamps, stores and rotates it; the daemon never writes log
files of its own. A fault that repeats on every control tick (500 times a second) would otherwise flood the
journal and push out the line that explains it, so `RateLimiter` lets a given message template through N times
per interval and reports how many it held back on the next line that passes.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import sys
import time
from collections.abc import Callable
from typing import Any, Literal, TextIO

__all__ = ["JsonFormatter", "RateLimiter", "TextFormatter", "setup_logging"]

LogFormat = Literal["text", "json"]

# Attributes every LogRecord has; anything else on a record came from `extra=` and is worth printing.
_STANDARD_ATTRS = frozenset(logging.LogRecord("", 0, "", 0, "", None, None).__dict__) | {
    "message",
    "asctime",
    "taskName",
    # uvicorn puts an ANSI-coloured copy of its message template on its records for its own formatter; the
    # plain message is already the line, and escape codes in the journal are noise.
    "color_message",
}


def _extra_fields(record: logging.LogRecord) -> dict[str, Any]:
    return {k: v for k, v in record.__dict__.items() if k not in _STANDARD_ATTRS and not k.startswith("_")}


def _utc_iso(created: float) -> str:
    stamp = dt.datetime.fromtimestamp(created, tz=dt.UTC)
    return stamp.isoformat(timespec="milliseconds").replace("+00:00", "Z")


class TextFormatter(logging.Formatter):
    """`<UTC time> <LEVEL> <logger>: <message> key=value ...`; a traceback follows on its own lines."""

    def format(self, record: logging.LogRecord) -> str:
        line = f"{_utc_iso(record.created)} {record.levelname} {record.name}: {record.getMessage()}"
        extras = _extra_fields(record)
        if extras:
            line += " " + " ".join(
                f"{k}={v!r}" if isinstance(v, str) else f"{k}={v}" for k, v in extras.items()
            )
        if record.exc_info:
            line += "\n" + self.formatException(record.exc_info)
        elif record.stack_info:
            line += "\n" + self.formatStack(record.stack_info)
        return line


class JsonFormatter(logging.Formatter):
    """One JSON object per line: time, level, logger, message, the `extra=` fields and, if any, the traceback.

    A traceback is one string field, so an event stays one line for `journalctl -o cat | jq`.
    """

    def format(self, record: logging.LogRecord) -> str:
        entry: dict[str, Any] = {
            "time": _utc_iso(record.created),
            "level": record.levelname.lower(),
            "logger": record.name,
            "message": record.getMessage(),
        }
        for key, value in _extra_fields(record).items():
            # Never let an extra shadow the four fields every reader relies on.
            entry[key if key not in entry else f"extra_{key}"] = value
        if record.exc_info:
            entry["exception"] = self.formatException(record.exc_info)
        elif record.stack_info:
            entry["stack"] = self.formatStack(record.stack_info)
        # default=str: an odd extra (a Path, an enum, a numpy scalar) must not lose the whole event.
        return json.dumps(entry, default=str, ensure_ascii=False)


class RateLimiter(logging.Filter):
    """Lets each (logger, message template) pair through at most `burst` times per `interval` seconds.

    Only records at `level` or above are limited; lower ones always pass. The template is the unformatted
    message (`record.msg`), so `log.warning("arm %d stalled", 3)` and `... , 4)` count as the same line. The
    first record that passes after some were held back gets " (suppressed N similar lines)" appended.

    Attach it to a handler, not a logger: a logger's filters do not see records propagated from its children.

    Args:
        burst: records per key per interval that pass.
        interval: window length in seconds; a key's window opens at its first record after the last closed.
        level: lowest level that is limited.
        clock: monotonic time source in seconds; tests inject one.
        max_keys: bound on remembered keys, so a message built with an f-string cannot grow the table forever.
    """

    def __init__(
        self,
        burst: int = 5,
        interval: float = 10.0,
        *,
        level: int = logging.WARNING,
        clock: Callable[[], float] = time.monotonic,
        max_keys: int = 1024,
    ) -> None:
        super().__init__()
        if burst < 1:
            raise ValueError(f"RateLimiter burst must be at least 1, got {burst}")
        if interval <= 0:
            raise ValueError(f"RateLimiter interval must be positive, got {interval}")
        self.burst = burst
        self.interval = interval
        self.level = level
        self._clock = clock
        self._max_keys = max_keys
        # key -> [window start, passed in this window, suppressed since the last pass]
        self._state: dict[tuple[str, str], list[float]] = {}

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno < self.level:
            return True
        key = (record.name, str(record.msg))
        now = self._clock()
        state = self._state.get(key)
        if state is None:
            if len(self._state) >= self._max_keys:
                self._forget_expired(now)
            state = self._state[key] = [now, 0, 0]
        elif now - state[0] >= self.interval:
            state[0], state[1] = now, 0
        if state[1] >= self.burst:
            state[2] += 1
            return False
        state[1] += 1
        suppressed = int(state[2])
        if suppressed:
            state[2] = 0
            # Fold the note into the message itself so every formatter and handler shows it.
            record.msg = f"{record.getMessage()} (suppressed {suppressed} similar lines)"
            record.args = None
        return True

    def suppressed(self) -> int:
        """Records held back and not yet reported by a later pass, over all keys."""
        return sum(int(s[2]) for s in self._state.values())

    def _forget_expired(self, now: float) -> None:
        expired = [k for k, s in self._state.items() if now - s[0] >= self.interval and not s[2]]
        for key in expired:
            del self._state[key]
        if len(self._state) >= self._max_keys:
            # Everything is still live: drop the oldest window rather than grow without bound.
            oldest = min(self._state, key=lambda k: self._state[k][0])
            del self._state[oldest]


_HANDLER_MARK = "_hexapod_handler"


def _parse_level(level: str) -> int:
    number = logging.getLevelNamesMapping().get(level.strip().upper())
    if number is None:
        raise ValueError(f"unknown log level {level!r}; use debug, info, warning, error or critical")
    return number


def setup_logging(
    level: str,
    fmt: LogFormat = "text",
    *,
    stream: TextIO | None = None,
    rate_limit: tuple[int, float] | None = (5, 10.0),
    clock: Callable[[], float] = time.monotonic,
) -> None:
    """Send all logging to one stream (stderr by default) as text or JSON lines.

    Safe to call again, e.g. on SIGHUP with a new level: the handler installed by an earlier call is replaced,
    other handlers on the root logger are left alone.

    Args:
        level: "debug", "info", "warning", "error" or "critical" (any case), the `[log] level` config key.
        fmt: "text" or "json", the `[log] format` config key.
        stream: where lines go; default `sys.stderr`, which journald reads under systemd.
        rate_limit: (burst, interval seconds) for `RateLimiter` on warnings and above; None turns it off.
        clock: the rate limiter's clock.

    Raises:
        ValueError: naming the unknown level or format.
    """
    number = _parse_level(level)
    formatter: logging.Formatter
    if fmt == "text":
        formatter = TextFormatter()
    elif fmt == "json":
        formatter = JsonFormatter()
    else:
        raise ValueError(f"unknown log format {fmt!r}; use 'text' or 'json'")
    handler = logging.StreamHandler(sys.stderr if stream is None else stream)
    handler.setFormatter(formatter)
    if rate_limit is not None:
        burst, interval = rate_limit
        handler.addFilter(RateLimiter(burst, interval, clock=clock))
    setattr(handler, _HANDLER_MARK, True)
    root = logging.getLogger()
    for old in [h for h in root.handlers if getattr(h, _HANDLER_MARK, False)]:
        root.removeHandler(old)
        old.close()
    root.addHandler(handler)
    root.setLevel(number)
    # Python's own warnings.warn() output should reach the journal in the same format.
    logging.captureWarnings(True)
