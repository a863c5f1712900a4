"""`Calibration.angles_from_reading`, the control tick's one-reading form, gives exactly `angles_from_counts`."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from service.calibration import Calibration

_CALIBRATIONS = [
    Calibration.default(),
    Calibration(offset=np.array([0.0, 4095.0, 1.5, 2047.25, 3000.0, 12.0]),
                gain=np.array([-651.9, 1e-3, 7e5, -2.5, 651.9, -1e-6])),
]


@given(st.sampled_from(_CALIBRATIONS), st.lists(st.integers(0, 4095), min_size=6, max_size=6))
def test_one_reading_gives_the_same_floats_as_the_array_form(calibration: Calibration, counts: list[int]) -> None:
    want = calibration.angles_from_counts(counts).tolist()
    got = calibration.angles_from_reading(tuple(counts))
    assert type(got) is tuple and all(type(a) is float for a in got)
    assert got == tuple(want)


@pytest.mark.parametrize("n", [0, 5, 7])
def test_a_reading_of_the_wrong_size_is_refused(n: int) -> None:
    with pytest.raises(ValueError, match="6 readings"):
        Calibration.default().angles_from_reading((2048,) * n)
