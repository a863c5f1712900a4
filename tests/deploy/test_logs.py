"""Log lines as journald receives them: text or JSON, one per event, with repeats rate-limited by an injected clock."""

from __future__ import annotations

import io
import json
import logging
from collections.abc import Iterator

import pytest

from service.logs import RateLimiter, setup_logging


class FakeClock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture(autouse=True)
def restore_root_logger() -> Iterator[None]:
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    for h in root.handlers:
        if h not in handlers:
            root.removeHandler(h)
    root.setLevel(level)
    logging.captureWarnings(False)


def lines(stream: io.StringIO) -> list[str]:
    return stream.getvalue().splitlines()


def test_json_lines_parse_and_carry_fields_and_extras() -> None:
    out = io.StringIO()
    setup_logging("info", "json", stream=out)
    log = logging.getLogger("service.link")
    log.info("opened %s at %d baud", "/dev/hexapod-mcu", 1_000_000, extra={"port": "/dev/hexapod-mcu"})
    log.debug("not shown at info")
    try:
        raise OSError(5, "Input/output error")
    except OSError:
        log.exception("read failed\non two lines")

    got = lines(out)
    assert len(got) == 2  # the traceback stays inside its event's line
    first, second = (json.loads(line) for line in got)
    assert first["level"] == "info"
    assert first["logger"] == "service.link"
    assert first["message"] == "opened /dev/hexapod-mcu at 1000000 baud"
    assert first["port"] == "/dev/hexapod-mcu"
    assert first["time"].endswith("Z")
    assert second["level"] == "error"
    assert second["message"] == "read failed\non two lines"
    assert "Traceback" in second["exception"] and "Input/output error" in second["exception"]


def test_json_extra_cannot_shadow_core_fields_and_odd_values_survive() -> None:
    out = io.StringIO()
    setup_logging("debug", "json", stream=out)
    logging.getLogger("t").warning("m", extra={"level_hint": object(), "arm": 3})
    entry = json.loads(lines(out)[0])
    assert entry["arm"] == 3
    assert entry["level"] == "warning"
    assert entry["level_hint"].startswith("<object")


def test_text_format_one_line_with_level_logger_and_extras() -> None:
    out = io.StringIO()
    setup_logging("WARNING", "text", stream=out)
    logging.getLogger("service.controller").info("hidden")
    logging.getLogger("service.controller").warning("tracking error on arm %d", 4, extra={"error_deg": 6.5})
    (line,) = lines(out)
    assert " WARNING service.controller: tracking error on arm 4 error_deg=6.5" in line


@pytest.mark.parametrize("fmt", ["text", "json"])
def test_uvicorn_color_message_is_not_printed(fmt: str, monkeypatch: pytest.MonkeyPatch) -> None:
    # The daemon runs uvicorn with log_config=None, so its loggers are left as Python makes them; another test's
    # uvicorn may have configured them (level, propagation) in this process.
    uvicorn_error = logging.getLogger("uvicorn.error")
    monkeypatch.setattr(uvicorn_error, "level", logging.NOTSET)
    monkeypatch.setattr(uvicorn_error, "propagate", True)
    monkeypatch.setattr(uvicorn_error, "disabled", False)
    monkeypatch.setattr(uvicorn_error, "handlers", [])
    monkeypatch.setattr(logging.getLogger("uvicorn"), "level", logging.NOTSET)
    monkeypatch.setattr(logging.getLogger("uvicorn"), "propagate", True)
    logging.getLogger().manager._clear_cache()  # type: ignore[attr-defined]
    out = io.StringIO()
    setup_logging("info", fmt, stream=out)  # type: ignore[arg-type]
    # What uvicorn attaches to its start-up lines (uvicorn/server.py), next to a real extra of ours.
    logging.getLogger("uvicorn.error").info(
        "Uvicorn running on %s", "http://127.0.0.1:8000",
        extra={"color_message": "Uvicorn running on \x1b[1m%s\x1b[0m", "port": 8000},
    )
    (line,) = lines(out)
    assert "color_message" not in line
    assert "\x1b" not in line and "\\u001b" not in line
    assert "Uvicorn running on http://127.0.0.1:8000" in line
    if fmt == "text":
        assert "port=8000" in line
    else:
        assert json.loads(line)["port"] == 8000


def test_setup_again_replaces_only_its_own_handler() -> None:
    other = logging.StreamHandler(io.StringIO())
    logging.getLogger().addHandler(other)
    first, second = io.StringIO(), io.StringIO()
    setup_logging("info", "text", stream=first)
    setup_logging("debug", "json", stream=second)  # e.g. SIGHUP with a new level
    logging.getLogger("x").debug("after reload")
    assert first.getvalue() == ""
    assert json.loads(lines(second)[0])["message"] == "after reload"
    assert other in logging.getLogger().handlers
    logging.getLogger().removeHandler(other)


@pytest.mark.parametrize(("level", "fmt", "named"), [("loud", "text", "loud"), ("info", "xml", "xml")])
def test_bad_level_or_format_is_named(level: str, fmt: str, named: str) -> None:
    with pytest.raises(ValueError, match=named):
        setup_logging(level, fmt, stream=io.StringIO())  # type: ignore[arg-type]


def test_rate_limiter_counts_suppressed_lines_and_reports_them() -> None:
    clock = FakeClock()
    out = io.StringIO()
    setup_logging("info", "text", stream=out, rate_limit=(3, 10.0), clock=clock)
    log = logging.getLogger("service.controller")
    for arm in range(10):
        log.warning("arm %d over its drive speed limit", arm)
    log.warning("a different warning")  # another template has its own budget
    log.info("info lines are never limited")
    assert len(lines(out)) == 5
    assert [line.split(": ", 1)[1] for line in lines(out)[:3]] == [
        f"arm {i} over its drive speed limit" for i in range(3)
    ]

    clock.now += 9.9  # still the same window
    log.warning("arm %d over its drive speed limit", 11)
    assert len(lines(out)) == 5

    clock.now += 0.2  # window over: the next line passes and reports what was held back (7 + 1)
    log.warning("arm %d over its drive speed limit", 12)
    assert lines(out)[-1].endswith("arm 12 over its drive speed limit (suppressed 8 similar lines)")
    log.warning("arm %d over its drive speed limit", 13)
    assert lines(out)[-1].endswith("arm 13 over its drive speed limit")


def test_rate_limiter_keys_on_logger_and_template() -> None:
    clock = FakeClock()
    limiter = RateLimiter(burst=1, interval=5.0, clock=clock)

    def record(name: str, msg: str, level: int = logging.WARNING) -> logging.LogRecord:
        return logging.LogRecord(name, level, __file__, 1, msg, None, None)

    assert limiter.filter(record("a", "stale state"))
    assert not limiter.filter(record("a", "stale state"))
    assert limiter.filter(record("b", "stale state"))
    assert limiter.filter(record("a", "other"))
    assert limiter.filter(record("a", "stale state", logging.INFO))
    assert limiter.suppressed() == 1
    clock.now += 5.0
    passed = record("a", "stale state")
    assert limiter.filter(passed)
    assert passed.getMessage() == "stale state (suppressed 1 similar lines)"
    assert limiter.suppressed() == 0


def test_rate_limiter_table_is_bounded() -> None:
    clock = FakeClock()
    limiter = RateLimiter(burst=1, interval=1.0, clock=clock, max_keys=8)
    for i in range(100):
        limiter.filter(logging.LogRecord("x", logging.WARNING, __file__, 1, f"built {i}", None, None))
        clock.now += 0.01
    assert len(limiter._state) <= 8


@pytest.mark.parametrize(("burst", "interval"), [(0, 1.0), (1, 0.0)])
def test_rate_limiter_rejects_nonsense(burst: int, interval: float) -> None:
    with pytest.raises(ValueError):
        RateLimiter(burst, interval)
