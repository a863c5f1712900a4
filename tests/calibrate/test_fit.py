"""The fit and the decision to write it: random pots are recovered, and every bad fit is refused by its own check."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.calibrate.fit import (
    ChannelFit,
    Criteria,
    FitError,
    Station,
    calibration_from_fits,
    fit_channel,
    judge,
)

FULL_SCALE = 4095
LIMITS = (math.radians(-80.0), math.radians(80.0))


def readings(offset: float, gain_deg: float, angle_deg: float, noise: float, n: int,
             rng: np.random.Generator) -> tuple[int, ...]:
    """What a 12-bit ADC reads from a linear pot: rounded, noisy, clipped."""
    ideal = offset + gain_deg * angle_deg
    raw = np.rint(ideal + rng.normal(0.0, noise, n)) if noise else np.full(n, np.rint(ideal))
    return tuple(int(c) for c in np.clip(raw, 0, FULL_SCALE))


def measure(offset: float, gain_deg: float, angles_deg: list[float], noise: float, n: int, seed: int) -> list[Station]:
    rng = np.random.default_rng(seed)
    return [Station(math.radians(a), readings(offset, gain_deg, a, noise, n, rng)) for a in angles_deg]


pots = st.tuples(
    st.floats(1200.0, 2880.0),  # offset, counts: ±80° at 14 counts/° stays inside the ADC range
    st.floats(8.0, 14.0),  # |gain|, counts per degree
    st.booleans(),  # the pot turns the other way
    st.floats(0.0, 1.0),  # noise, counts rms (the simulator's is 0.5)
)


@settings(max_examples=60)
@given(pot=pots, stations=st.integers(2, 8), n=st.integers(30, 100), seed=st.integers(0, 2**32 - 1))
def test_random_pots_are_recovered_within_a_fifth_of_a_degree(
    pot: tuple[float, float, bool, float], stations: int, n: int, seed: int
) -> None:
    offset, magnitude, flipped, noise = pot
    gain = -magnitude if flipped else magnitude
    angles = list(np.linspace(-75.0, 75.0, stations))
    fit = fit_channel(2, measure(offset, gain, angles, noise, n, seed), FULL_SCALE)

    assert fit.drive == 2
    assert fit.stations == stations and fit.readings == stations * n
    # The angle the fitted line gives for the pot's true reading, anywhere in the drive limits.
    probe = np.linspace(-80.0, 80.0, 33)
    recovered = (offset + gain * probe - fit.offset) / math.radians(fit.gain)
    assert np.max(np.abs(recovered - probe)) <= 0.2
    # The residual tells the noise (plus the ADC's rounding) as an angle; it cannot be much more.
    assert fit.residual_counts <= 1.5 * noise + 0.5
    assert math.isclose(math.degrees(fit.residual) * abs(math.radians(fit.gain)), fit.residual_counts,
                        rel_tol=1e-9, abs_tol=1e-12)
    assert judge([_good(d) if d != 2 else fit for d in range(6)], Criteria(drive_limits=LIMITS)).ok


def _good(drive: int) -> ChannelFit:
    return fit_channel(drive, measure(2000.0, 13.0, [-60.0, 0.0, 60.0], 0.5, 50, drive), FULL_SCALE)


def _six(bad: ChannelFit) -> list[ChannelFit]:
    return [bad if d == bad.drive else _good(d) for d in range(6)]


@settings(max_examples=40)
@given(drive=st.integers(0, 5), noise=st.floats(10.0, 60.0), gain=st.floats(8.0, 14.0), seed=st.integers(0, 2**16))
def test_a_residual_over_the_bound_is_refused_naming_the_drive_and_the_residual(
    drive: int, noise: float, gain: float, seed: int
) -> None:
    # Noise of 10+ counts is ≥ 0.7° rms at 14 counts/°: well over the 0.25° bound.
    fit = fit_channel(drive, measure(2000.0, gain, [-60.0, -20.0, 20.0, 60.0], noise, 60, seed), FULL_SCALE)
    criteria = Criteria(drive_limits=LIMITS, max_deviation=math.radians(90.0))  # only the residual is at stake
    assert fit.residual > criteria.max_residual
    verdict = judge(_six(fit), criteria)

    assert not verdict.ok
    residual = [p for p in verdict.problems if p.check == "residual"]
    assert [p.drive for p in residual] == [drive]
    assert f"drive {drive}" in residual[0].message
    assert f"{math.degrees(fit.residual):.3f}°" in residual[0].message


def test_the_residual_bound_is_configurable() -> None:
    fit = fit_channel(0, measure(2000.0, 13.0, [-60.0, 0.0, 60.0], 3.0, 80, 1), FULL_SCALE)
    residual = math.degrees(fit.residual)
    assert 0.05 < residual < 1.0
    loose = Criteria(drive_limits=LIMITS, max_residual=math.radians(residual * 1.1))
    strict = Criteria(drive_limits=LIMITS, max_residual=math.radians(residual * 0.9))
    assert judge(_six(fit), loose).ok
    assert [p.check for p in judge(_six(fit), strict).problems] == ["residual"]


@given(drive=st.integers(0, 5), kick=st.floats(12.0, 40.0), sign=st.sampled_from([-1.0, 1.0]))
def test_a_station_off_the_line_is_refused_as_nonlinear(drive: int, kick: float, sign: float) -> None:
    stations = measure(2000.0, 13.0, [-60.0, -30.0, 0.0, 30.0, 60.0], 0.0, 40, drive)
    bent = stations[2]
    stations[2] = Station(bent.angle, tuple(int(c + sign * kick) for c in bent.readings))  # ≥ 0.9° off
    fit = fit_channel(drive, stations, FULL_SCALE)
    problems = judge(_six(fit), Criteria(drive_limits=LIMITS, max_residual=math.radians(5.0))).problems
    assert [(p.drive, p.check) for p in problems] == [(drive, "linearity")]


def test_a_pot_that_does_not_turn_is_refused_for_its_gain() -> None:
    fit = fit_channel(4, [Station(math.radians(a), (2050,) * 20) for a in (-60.0, 0.0, 60.0)], FULL_SCALE)
    assert fit.gain == pytest.approx(0.0, abs=1e-9)
    assert "gain" in {p.check for p in judge(_six(fit), Criteria(drive_limits=LIMITS)).problems}


def test_a_pot_that_saturates_inside_the_drive_limits_is_refused_for_its_range() -> None:
    # 3500 + 13·60 > 4095: the top station reads full scale and is left out; the line says the pot ends at ~46°.
    fit = fit_channel(1, measure(3500.0, 13.0, [-60.0, -30.0, 0.0, 30.0, 60.0], 0.5, 40, 3), FULL_SCALE)
    assert fit.saturated == 40
    assert fit.usable[1] < LIMITS[1]
    problems = judge(_six(fit), Criteria(drive_limits=LIMITS)).problems
    assert [(p.drive, p.check) for p in problems] == [(1, "range")]


def test_stations_too_close_together_are_refused_for_their_span() -> None:
    fit = fit_channel(3, measure(2000.0, 13.0, [-5.0, 5.0], 0.5, 50, 4), FULL_SCALE)
    problems = judge(_six(fit), Criteria(drive_limits=LIMITS)).problems
    assert [(p.drive, p.check) for p in problems] == [(3, "span")]


def test_one_angle_is_no_line() -> None:
    with pytest.raises(FitError, match="drive 5: needs readings at two different angles"):
        fit_channel(5, measure(2000.0, 13.0, [10.0, 10.0], 0.5, 10, 0), FULL_SCALE)
    with pytest.raises(FitError, match="saturated"):
        fit_channel(5, [Station(0.0, (0,) * 5), Station(1.0, (4095,) * 5)], FULL_SCALE)


def test_judge_wants_one_fit_per_drive_in_order() -> None:
    fits = [_good(d) for d in range(6)]
    with pytest.raises(ValueError, match="one fit per drive"):
        judge(fits[::-1], Criteria())
    with pytest.raises(ValueError, match="one fit per drive"):
        calibration_from_fits(fits[:5])


@pytest.mark.parametrize("field", ["max_residual", "max_deviation", "min_gain", "min_span"])
def test_criteria_refuse_bounds_that_are_no_bounds(field: str) -> None:
    with pytest.raises(ValueError, match=field):
        Criteria(**{field: 0.0})  # type: ignore[arg-type]


def test_the_fits_become_the_calibration_the_daemon_loads() -> None:
    truth = [(1930.0, 13.65), (2165.0, -13.52), (1995.0, 13.81), (2110.0, -13.40), (2050.0, 13.58), (1870.0, -13.7)]
    fits = [fit_channel(d, measure(o, g, [-70.0, -20.0, 30.0, 70.0], 0.5, 80, d), FULL_SCALE)
            for d, (o, g) in enumerate(truth)]
    cal = calibration_from_fits(fits, adc_bits=12)
    angles = np.radians([[-50.0, -25.0, 0.0, 15.0, 40.0, 75.0]])
    counts = np.array([o for o, _ in truth]) + np.array([g for _, g in truth]) * np.degrees(angles)
    assert np.max(np.abs(np.degrees(cal.angles_from_counts(counts) - angles))) <= 0.05
