"""The servo model alone, in simulated time: rate and acceleration limits, time constant, hard stops."""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.sim.servo import ServoBank, ServoParams

DT = 1e-4  # 0.1 ms sampling of the simulated trajectory


def trajectory(bank: ServoBank, seconds: float, dt: float = DT) -> tuple[np.ndarray, np.ndarray]:
    angles, speeds = [bank.angles], [bank.speeds]
    for _ in range(round(seconds / dt)):
        bank.step(dt)
        angles.append(bank.angles)
        speeds.append(bank.speeds)
    return np.array(angles), np.array(speeds)


def powered(params: ServoParams | None = None, count: int = 1, start: float = 0.0) -> ServoBank:
    bank = ServoBank(count, params, np.full(count, start))
    bank.power(True)
    return bank


def test_defaults_are_the_specified_servo() -> None:
    p = ServoParams()
    assert p.max_rate == pytest.approx(math.radians(360.0))
    assert p.time_constant == pytest.approx(0.020)
    assert p.limit == pytest.approx(math.radians(95.0))
    # Without this the first-order deceleration could not be followed and drives would overshoot.
    assert p.max_accel > p.max_rate / p.time_constant


def test_large_step_is_rate_limited_and_reaches_the_limit() -> None:
    bank = powered()
    bank.set_targets([math.radians(90.0)])
    angles, _ = trajectory(bank, 0.6)
    rate = np.abs(np.diff(angles[:, 0])) / DT
    limit = ServoParams().max_rate
    assert rate.max() <= limit * (1 + 1e-9)
    assert rate.max() >= 0.99 * limit  # the limit is what shaped the move, not something slower
    assert angles[-1, 0] == pytest.approx(math.radians(90.0), abs=1e-4)
    assert angles[:, 0].max() <= math.radians(90.0) + 1e-9  # no overshoot


def test_speed_changes_no_faster_than_the_acceleration_limit() -> None:
    params = ServoParams(max_accel=math.radians(5000.0))
    bank = powered(params)
    bank.set_targets([math.radians(60.0)])
    _, speeds = trajectory(bank, 0.5)
    accel = np.abs(np.diff(speeds[:, 0])) / DT
    assert accel.max() <= params.max_accel * (1 + 1e-9)
    assert accel.max() >= 0.99 * params.max_accel


def t63(params: ServoParams, step: float) -> float:
    bank = powered(params)
    bank.set_targets([step])
    angles, _ = trajectory(bank, 8 * params.time_constant)
    first = int(np.argmax(angles[:, 0] >= (1 - math.exp(-1)) * step))
    assert first > 0
    return first * DT


@pytest.mark.parametrize("tau", [0.020, 0.050])
def test_small_step_time_constant(tau: float) -> None:
    # A 1° step stays clear of the rate limit; the acceleration limit only delays the start a little.
    measured = t63(ServoParams(time_constant=tau), math.radians(1.0))
    assert measured == pytest.approx(tau, rel=0.15)


def test_hard_stops_hold_the_crank_at_95_degrees() -> None:
    bank = powered(count=2)
    bank.set_targets([math.radians(150.0), -math.radians(150.0)])
    angles, speeds = trajectory(bank, 1.0)
    limit = math.radians(95.0)
    assert np.abs(angles).max() <= limit + 1e-12
    np.testing.assert_allclose(angles[-1], [limit, -limit])
    np.testing.assert_array_equal(speeds[-1], [0.0, 0.0])


def test_initial_angles_beyond_the_stops_are_clipped() -> None:
    bank = ServoBank(1, None, [math.radians(120.0)])
    assert bank.angles[0] == pytest.approx(math.radians(95.0))


def test_unpowered_drives_hold_where_they_are() -> None:
    bank = powered(count=3)
    bank.set_targets(np.radians([40.0, -20.0, 10.0]))
    trajectory(bank, 0.05)  # mid-move, at speed
    assert np.abs(bank.speeds).max() > 0.5
    here = bank.angles
    bank.power(False)
    bank.set_targets(np.zeros(3))
    trajectory(bank, 0.3)
    np.testing.assert_array_equal(bank.angles, here)
    # Powered again, they hold too: the stale target does not pull them.
    bank.power(True)
    trajectory(bank, 0.3)
    np.testing.assert_allclose(bank.angles, here, atol=1e-12)


def test_a_stalled_drive_stops_following_and_the_others_do_not() -> None:
    bank = powered(count=3)
    bank.stall(1)
    bank.set_targets(np.radians([30.0, 30.0, 30.0]))
    trajectory(bank, 0.5)
    np.testing.assert_allclose(bank.angles, np.radians([30.0, 0.0, 30.0]), atol=1e-4)
    bank.stall(1, False)
    trajectory(bank, 0.5)
    np.testing.assert_allclose(bank.angles, np.radians([30.0, 30.0, 30.0]), atol=1e-4)


def test_one_long_step_equals_many_short_ones() -> None:
    a, b = powered(count=2), powered(count=2)
    for bank in (a, b):
        bank.set_targets(np.radians([80.0, -3.0]))
    a.step(0.137)
    trajectory(b, 0.137, dt=0.137 / 137)
    np.testing.assert_allclose(a.angles, b.angles, atol=1e-9)


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="time_constant"):
        ServoParams(time_constant=0.0)
    bank = powered()
    with pytest.raises(ValueError, match="dt"):
        bank.step(-1.0)
    with pytest.raises(ValueError, match="shape"):
        bank.set_targets([0.0, 1.0])
