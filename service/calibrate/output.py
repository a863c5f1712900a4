"""The calibration's results for people and for the daemon: the report table, and the TOML file with its backup."""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import tempfile
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

import tomli_w

from service.calibrate.fit import ChannelFit, Verdict
from service.calibration import Calibration

__all__ = ["backup_path", "format_report", "write_calibration"]


def _range(r: tuple[float, float]) -> str:
    return f"{math.degrees(r[0]):7.1f} .. {math.degrees(r[1]):6.1f}"


def format_report(fits: Sequence[ChannelFit], verdict: Verdict) -> list[str]:
    """The table of fits and the verdict's summary, one line per list entry (the refusals go to stderr).

    Args:
        fits: one per drive.
        verdict: `judge`'s decision on them.

    Returns:
        Lines of text (no newlines).
    """
    lines = [
        "drive   offset     gain   residual         linearity   usable range (ADC)   stations measured   points",
        "        counts  counts/°  °       counts   °           °                    °",
    ]
    for f in fits:
        lines.append(
            f"{f.drive:5d}  {f.offset:7.1f}  {math.radians(f.gain):8.3f}  {math.degrees(f.residual):6.3f}  "
            f"{f.residual_counts:6.2f}   {math.degrees(f.deviation):6.3f}      {_range(f.usable)}     "
            f"{_range(f.measured)}    {f.stations} × {f.readings // max(f.stations, 1)}"
            + (f" ({f.saturated} saturated left out)" if f.saturated else "")
        )
    n = len(verdict.problems)
    lines.append("all checks passed" if verdict.ok else f"{n} check{'s' if n > 1 else ''} failed (on stderr)")
    return lines


def backup_path(path: Path, now: datetime) -> Path:
    """Where the old file goes: beside it, named with the time (``cal.toml`` → ``cal.toml.20250101T120000.bak``);
    a number is added when that name is taken (two calibrations in one second)."""
    stem = f"{path.name}.{now:%Y%m%dT%H%M%S}"
    candidate = path.with_name(f"{stem}.bak")
    n = 1
    while candidate.exists():
        candidate = path.with_name(f"{stem}-{n}.bak")
        n += 1
    return candidate


def write_calibration(
    path: Path, calibration: Calibration, header: Sequence[str], *, now: datetime | None = None
) -> Path | None:
    """Write the ``[calibration]`` table the daemon reads, after copying any old file aside.

    The new file is written to a temporary file in the same folder, read back with `Calibration.from_toml` and
    compared, and only then renamed over the old one: a crash or a full disk leaves the old file (or its backup),
    never half a file.

    Args:
        path: the file to write.
        calibration: what to write.
        header: comment lines for the top of the file (what wrote it, the figures of merit).
        now: the time for the backup's name (default: now).

    Returns:
        The backup's path, or None when there was no old file.

    Raises:
        OSError: the folder is not writable, the backup cannot be made (then nothing was changed).
        ValueError: the written file does not read back as the same calibration (a bug; nothing was changed).
    """
    text = "".join(f"# {line}\n".replace("# \n", "#\n") for line in header)
    text += "\n" + tomli_w.dumps({"calibration": calibration.to_mapping()})
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        back = Calibration.from_toml(tmp)
        # counts/° in the file, counts/rad in memory: the round trip may change the last bit, not more.
        same = back.adc_bits == calibration.adc_bits and all(
            math.isclose(x, y, rel_tol=1e-12, abs_tol=1e-9)
            for x, y in zip([*back.offset, *back.gain], [*calibration.offset, *calibration.gain], strict=True))
        if not same:
            raise ValueError(f"{path}: the file written does not read back as the calibration fitted")
        backup = None
        if path.exists():
            backup = backup_path(path, now or datetime.now())
            shutil.copy2(path, backup)
        # mkstemp makes the file 0600; a calibration is no secret and the daemon may run as another user.
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return backup
