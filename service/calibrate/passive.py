"""Passive calibration: drives off, the user holds each crank against the marks of a printed jig.

For a robot whose calibration is unknown or far off (the active calibration needs to know roughly where the drives
are before it enables them), or whose drives must not move. The jig's marks are the known angles; the readings are
averaged while the user holds still, and each position is checked before it is kept: the drive asked for must be
the one that moved, and the hand must have been steady.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from service.calibrate.connection import McuConnection
from service.calibrate.errors import Aborted, CalibrateError
from service.calibrate.fit import Station

__all__ = ["Jig", "JigError", "run_passive"]

_DEFAULT_POSITIONS_DEG = (-45.0, 45.0)
_MIN_MOVE_COUNTS = 15.0  # between two marks ≥ 30° apart a pot of ≥ 2 counts/° moves ≥ 60 counts: 15 is "did not"
_MAX_SPREAD_COUNTS = 4.0  # rms of one position's readings: ADC noise is ~1 count; more is a hand that moved


class JigError(CalibrateError, ValueError):
    """The jig definition is unreadable or wrong; the message names the file and the key."""


@dataclass(frozen=True, slots=True)
class Jig:
    """The printed jig: the drive angles its marks stand for, the same for every drive.

    Attributes:
        name: what to call it in prompts and in the written file.
        positions: rad, at least two distinct angles, in the order they are asked for.
    """

    name: str
    positions: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.positions) < 2 or len(set(self.positions)) != len(self.positions):
            raise JigError(f"jig {self.name!r}: needs at least two distinct positions, got "
                           f"{[round(math.degrees(p), 3) for p in self.positions]}°")

    @classmethod
    def default(cls) -> Jig:
        """The jig of docs/calibration.md: marks at −45° and +45° from the crank's horizontal (0°)."""
        return cls("the standard jig (docs/calibration.md)", tuple(math.radians(p) for p in _DEFAULT_POSITIONS_DEG))

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], source: str = "jig") -> Jig:
        """From the ``[jig]`` table: ``name`` (text), ``positions_deg`` (list of degrees).

        Raises:
            JigError: a key is missing, unknown or bad.
        """
        unknown = sorted(set(table) - {"name", "positions_deg"})
        if unknown:
            raise JigError(f"{source}: jig.{unknown[0]}: unknown key (expected name, positions_deg)")
        name = table.get("name", source)
        if not isinstance(name, str):
            raise JigError(f"{source}: jig.name: must be text")
        positions = table.get("positions_deg")
        if not isinstance(positions, list) or not positions:
            raise JigError(f"{source}: jig.positions_deg: must be a list of angles in degrees")
        values = []
        for i, p in enumerate(positions):
            if isinstance(p, bool) or not isinstance(p, int | float) or not math.isfinite(p) or not -180 <= p <= 180:
                raise JigError(f"{source}: jig.positions_deg[{i}]: must be a number of degrees in [-180, 180], "
                               f"got {p!r}")
            values.append(math.radians(float(p)))
        return cls(name, tuple(values))

    @classmethod
    def from_toml(cls, path: Path | str) -> Jig:
        """Read a jig definition file (its ``[jig]`` table).

        Raises:
            JigError: unreadable, not TOML, or a bad key.
        """
        try:
            document = tomllib.loads(Path(path).read_text(encoding="utf-8"))
        except OSError as exc:
            raise JigError(f"{path}: cannot read: {exc.strerror or exc}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise JigError(f"{path}: not valid TOML: {exc}") from exc
        table = document.get("jig")
        if not isinstance(table, dict):
            raise JigError(f"{path}: no [jig] table")
        return cls.from_mapping(table, str(path))


async def run_passive(
    conn: McuConnection,
    jig: Jig,
    samples: int,
    ask: Callable[[str], Awaitable[str | None]],
    say: Callable[[str], None],
    channels: int = 6,
) -> list[tuple[Station, ...]]:
    """Measure every drive at every mark of the jig, the drives off.

    Args:
        conn: an open connection, drives off.
        jig: the marks.
        samples: readings averaged per position.
        ask: shows a prompt and returns the line typed (None at the end of input).
        say: messages for the user.
        channels: drives.

    Returns:
        Per drive, its stations.

    Raises:
        Aborted: the user typed ``q`` or the input ended.
        LinkFailed, PortBusy: as `McuConnection.next_state`.
    """
    result: list[tuple[Station, ...]] = []
    previous: np.ndarray[Any, np.dtype[np.float64]] | None = None
    for drive in range(channels):
        stations: list[Station] = []
        for position in jig.positions:
            while True:
                line = await ask(
                    f"drive {drive}: hold its crank against the {math.degrees(position):g}° mark of "
                    f"{jig.name} and press Enter (q to quit)"
                )
                if line is None or line.strip().lower() in ("q", "quit"):
                    raise Aborted("stopped at the user's request: nothing was written")
                events = await conn.fresh_states(samples)
                block = np.array([e.state.adc for e in events], dtype=np.float64)
                reason = _reject(drive, block, previous, bool(stations))
                if reason is None:
                    break
                say(f"  {reason}; press Enter to read again")
            previous = block.mean(axis=0)
            stations.append(Station(position, tuple(int(c) for c in block[:, drive])))
            say(f"  drive {drive} at {math.degrees(position):g}°: {previous[drive]:.1f} counts "
                f"(±{block[:, drive].std():.1f})")
        result.append(tuple(stations))
    return result


def _reject(
    drive: int, block: np.ndarray[Any, np.dtype[np.float64]], previous: np.ndarray[Any, np.dtype[np.float64]] | None,
    moved_yet: bool,
) -> str | None:
    """Why these readings cannot be this drive at the mark asked for, or None if they can."""
    spread = float(block[:, drive].std())
    if spread > _MAX_SPREAD_COUNTS:
        return f"the reading of drive {drive} moved while it was read (±{spread:.1f} counts): hold it still"
    if previous is None or not moved_yet:
        return None  # the first mark of a drive: nothing to compare with on this drive
    change = np.abs(block.mean(axis=0) - previous)
    if change[drive] < _MIN_MOVE_COUNTS:
        other = int(np.argmax(change))
        if other != drive and change[other] >= _MIN_MOVE_COUNTS:
            return (f"drive {drive} did not move ({change[drive]:.0f} counts) but drive {other} did "
                    f"({change[other]:.0f}): is that the crank you are holding?")
        return f"drive {drive} did not move since the last mark ({change[drive]:.0f} counts)"
    return None
