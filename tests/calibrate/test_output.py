"""The calibration file: what the daemon reads back, and the old file kept aside, never overwritten."""

from __future__ import annotations

from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from service.calibrate.output import backup_path, write_calibration
from service.calibration import Calibration

NEW = Calibration(offset=np.array([1900.5, 2200.0, 2040.25, 2080.0, 1990.0, 1950.0]),
                  gain=np.degrees([13.2, -13.9, 14.1, -13.1, 13.9, -13.3]))
WHEN = datetime(2025, 3, 4, 5, 6, 7)


def test_a_new_file_reads_back_as_the_calibration_with_its_header_and_no_backup(tmp_path: Path) -> None:
    path = tmp_path / "cal.toml"
    assert write_calibration(path, NEW, ["written by a test", "", "second line"], now=WHEN) is None
    text = path.read_text()
    assert text.startswith("# written by a test\n#\n# second line\n")
    back = Calibration.from_toml(path)
    assert np.allclose(back.offset, NEW.offset) and np.allclose(back.gain, NEW.gain)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.toml"]  # no temporary file left


def test_an_old_file_is_copied_aside_with_a_timestamp_before_it_is_replaced(tmp_path: Path) -> None:
    path = tmp_path / "cal.toml"
    old = Calibration.default()
    write_calibration(path, old, ["old"], now=WHEN)
    old_text = path.read_text()

    backup = write_calibration(path, NEW, ["new"], now=WHEN)
    assert backup == tmp_path / "cal.toml.20250304T050607.bak"
    assert backup.read_text() == old_text
    assert np.allclose(Calibration.from_toml(path).offset, NEW.offset)

    # A second calibration in the same second keeps both older files.
    again = write_calibration(path, old, ["again"], now=WHEN)
    assert again == tmp_path / "cal.toml.20250304T050607-1.bak"
    assert np.allclose(Calibration.from_toml(again).offset, NEW.offset)
    assert backup.read_text() == old_text


def test_when_the_backup_cannot_be_made_the_old_file_stays(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "cal.toml"
    write_calibration(path, Calibration.default(), ["old"], now=WHEN)
    before = path.read_text()

    def refuse(src: object, dst: object) -> None:
        raise PermissionError("no space for the backup")

    monkeypatch.setattr("service.calibrate.output.shutil.copy2", refuse)
    with pytest.raises(PermissionError):
        write_calibration(path, NEW, ["new"], now=WHEN)
    assert path.read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.toml"]


def test_backup_names_do_not_collide(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    first = backup_path(path, WHEN)
    first.write_text("x")
    assert backup_path(path, WHEN) != first
