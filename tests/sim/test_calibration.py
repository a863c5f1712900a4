"""Calibration: the default file, unit conversion, round trips, and errors that name the bad key."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from service.calibration import Calibration, CalibrationFileError, CalibrationValueError

GOOD = """
[calibration]
adc_bits = 12
offset = [2000, 2010, 2020, 2030, 2040, 2050]
gain = [10.0, -10.0, 12.0, -12.0, 14.0, -14.0]
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "cal.toml"
    path.write_text(text)
    return path


def test_file_units_are_counts_and_counts_per_degree(tmp_path: Path) -> None:
    cal = Calibration.from_toml(write(tmp_path, GOOD))
    one_degree = np.full(6, math.radians(1.0))
    # 10 counts per degree in the file: one degree moves channel 0 by 10 counts, channel 1 by -10.
    np.testing.assert_array_equal(cal.counts_from_angles(np.zeros(6)), [2000, 2010, 2020, 2030, 2040, 2050])
    np.testing.assert_array_equal(cal.counts_from_angles(one_degree) - cal.counts_from_angles(np.zeros(6)),
                                  [10, -10, 12, -12, 14, -14])
    np.testing.assert_allclose(cal.gain[0], 10.0 * 180.0 / math.pi)


def test_default_matches_a_300_degree_12_bit_pot_and_differs_per_channel() -> None:
    cal = Calibration.default()
    assert cal.adc_bits == 12
    per_degree = np.abs(np.radians(cal.gain))
    np.testing.assert_allclose(per_degree, 4096 / 300, rtol=0.03)
    assert np.all(np.abs(cal.offset - 2048) < 250)  # near mid-scale
    assert len(set(cal.offset.tolist())) == 6
    assert len(set(cal.gain.tolist())) == 6
    assert (cal.gain > 0).any() and (cal.gain < 0).any()
    # The whole ±95° travel stays inside the ADC range on every channel.
    for sign in (-1.0, 1.0):
        counts = cal.offset + cal.gain * sign * math.radians(95.0)
        assert np.all((counts > 0) & (counts < cal.full_scale))


@pytest.mark.parametrize("degrees", [-30.0, 0.0, 30.0])
def test_swapped_channels_show_even_with_all_drives_at_one_angle(degrees: float) -> None:
    # At the home pose all six drives sit at the same angle: the hardest case for spotting a swap.
    cal = Calibration.default()
    angles = np.full(6, math.radians(degrees))
    counts = cal.counts_from_angles(angles)
    for i, j in itertools.combinations(range(6), 2):
        swapped = counts.copy()
        swapped[[i, j]] = swapped[[j, i]]
        error = np.abs(cal.angles_from_counts(swapped) - angles).max()
        assert error > math.radians(2.0), f"swapping channels {i} and {j} goes unnoticed at {degrees}°"


def test_a_lost_sign_shows() -> None:
    cal = Calibration.default()
    angles = np.full(6, math.radians(10.0))
    counts = cal.counts_from_angles(angles)
    for i in range(6):
        mirrored = counts.copy()
        mirrored[i] = round(2 * cal.offset[i] - counts[i])  # the pot read the other way round
        error = abs(cal.angles_from_counts(mirrored)[i] - angles[i])
        assert error == pytest.approx(math.radians(20.0), abs=math.radians(0.2))


def test_counts_to_angles_to_counts_is_exact_over_the_adc_range() -> None:
    cal = Calibration.default()
    counts = np.tile(np.arange(0, 4096), (6, 1)).T  # (4096, 6)
    np.testing.assert_array_equal(cal.counts_from_angles(cal.angles_from_counts(counts)), counts)


def test_angles_to_counts_to_angles_within_half_a_count() -> None:
    cal = Calibration.default()
    rng = np.random.default_rng(7)
    angles = rng.uniform(-math.radians(95), math.radians(95), (500, 6))
    back = cal.angles_from_counts(cal.counts_from_angles(angles))
    assert np.all(np.abs(back - angles) <= 0.5 / np.abs(cal.gain) + 1e-12)


def test_counts_are_clipped_to_the_adc_range() -> None:
    cal = Calibration.default()
    far = np.full(6, math.radians(200.0))
    counts = cal.counts_from_angles(np.stack([far, -far]))
    assert counts.min() == 0 and counts.max() == 4095


def test_mapping_round_trip() -> None:
    cal = Calibration.default()
    again = Calibration.from_mapping(cal.to_mapping())
    np.testing.assert_allclose(again.gain, cal.gain, rtol=1e-12)
    np.testing.assert_array_equal(again.offset, cal.offset)


def test_arrays_are_read_only() -> None:
    cal = Calibration.default()
    with pytest.raises(ValueError):
        cal.gain[0] = 1.0


@pytest.mark.parametrize(
    ("text", "key"),
    [
        (GOOD.replace("gain = [10.0, -10.0, 12.0, -12.0, 14.0, -14.0]\n", ""), "gain"),
        (GOOD.replace("gain = [10.0, -10.0, 12.0, -12.0, 14.0, -14.0]", "gain = [1, 2, 3, 4, 5]"), "gain"),
        (GOOD.replace("-12.0, 14.0", "0.0, 14.0"), "gain[3]"),
        (GOOD.replace("2020, 2030", '"2020", 2030'), "offset[2]"),
        (GOOD.replace("2050]", "5000]"), "offset[5]"),
        (GOOD.replace("gain = [10.0", "gain = [true"), "gain[0]"),
        (GOOD.replace("gain = [10.0", "gain = [nan"), "gain[0]"),
        (GOOD.replace("adc_bits = 12", "adc_bits = 12.5"), "adc_bits"),
        (GOOD.replace("adc_bits = 12", "adc_bits = 12\nofset = 3"), "ofset"),
        (GOOD.replace("offset = [2000, 2010, 2020, 2030, 2040, 2050]", "offset = 7"), "offset"),
        ("[geometry]\nx = 1\n", ""),
    ],
)
def test_bad_values_name_the_key(tmp_path: Path, text: str, key: str) -> None:
    with pytest.raises(CalibrationValueError) as info:
        Calibration.from_toml(write(tmp_path, text))
    assert info.value.key == key
    assert (f"calibration.{key}" if key else "calibration") in str(info.value)


def test_unreadable_or_invalid_files_raise_file_errors(tmp_path: Path) -> None:
    with pytest.raises(CalibrationFileError) as info:
        Calibration.from_toml(tmp_path / "missing.toml")
    assert "missing.toml" in str(info.value)
    with pytest.raises(CalibrationFileError, match="not valid TOML"):
        Calibration.from_toml(write(tmp_path, "[calibration\noffset = ["))
    # Both are ValueErrors, so a config checker can catch them with the rest.
    assert issubclass(CalibrationFileError, ValueError)
