"""Time scaling: the path parameter s(t) from 0 to 1 (`_Profile`, `_trapezoid`) and the blend b(t).

A `_Profile` is s(t) as constant-acceleration segments; `_trapezoid` builds the rest-to-rest one within rate and
acceleration caps. The blend (`_blend`, `_blend_many`) fades out a replaced goal's velocity: see
`service.trajectory.planner.plan` for why it keeps the commanded pose and velocity continuous.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class _Profile:
    """Normalised path parameter s(t) as consecutive constant-acceleration segments.

    ``segments`` holds ``(t0, s0, sdot0, sddot)`` per segment, in start-time order; the last one ends at
    ``duration`` with s = 1.
    """

    segments: tuple[tuple[float, float, float, float], ...]
    duration: float

    def at(self, t: float) -> tuple[float, float, float]:
        """s, ds/dt, d²s/dt² at ``t`` (0 <= t <= duration)."""
        t0, s0, v0, a = self.segments[0]
        for seg in self.segments[1:]:
            if t < seg[0]:
                break
            t0, s0, v0, a = seg
        dt = t - t0
        return s0 + v0 * dt + 0.5 * a * dt * dt, v0 + a * dt, a

    def at_many(self, times: FloatArray) -> FloatArray:
        """s at each of ``times`` (N,) (0 <= t <= duration), vectorised: what `at` gives one by one."""
        segments = np.array(self.segments)
        # The segment of t is the last one starting at or before it, as in `at`.
        index = np.maximum(np.searchsorted(segments[:, 0], times, side="right") - 1, 0)
        t0, s0, v0, a = segments[index].T
        dt = times - t0
        s: FloatArray = s0 + v0 * dt + 0.5 * a * dt * dt
        return s

    def peak_rate(self) -> float:
        """Largest ds/dt over the profile."""
        return max(max(abs(v0), abs(v0 + a * (self._end(i) - t0)))
                   for i, (t0, _, v0, a) in enumerate(self.segments))

    def _end(self, i: int) -> float:
        return self.segments[i + 1][0] if i + 1 < len(self.segments) else self.duration


def _trapezoid(rate_cap: float, accel_up: float, accel_down: float, duration: float | None) -> _Profile:
    """Rest-to-rest profile from s = 0 to 1: accelerate, cruise, decelerate.

    The fastest profile when ``duration`` is None; otherwise the one lasting ``duration`` that keeps the
    accelerations at their caps and cruises slower. The caller checks ``duration`` is feasible.

    Raises:
        ValueError: the caps and duration give no positive finite cruise rate (the caller's limits prevent it).
    """
    h = 0.5 / accel_up + 0.5 / accel_down  # distance covered per (cruise rate)² while speeding up and down
    if duration is None:
        # h is 0 only for accelerations past a float's range (a path too short to need any): cruise at the cap.
        rate = min(rate_cap, 1.0 / math.sqrt(h)) if h > 0.0 else rate_cap
    else:
        # Smaller root of h·v² − T·v + 1 = 0, in the form that does not cancel, and with T factored out so that
        # no T² overflows: 2 / (T·(1 + √(1 − 4h/T²))). T = 1e300 would otherwise give a rate of 0.
        rate = (2.0 / duration) / (1.0 + math.sqrt(max(1.0 - 4.0 * h / duration / duration, 0.0)))
    if not (rate > 0.0 and math.isfinite(rate)):
        raise ValueError(f"no trapezoid for rate cap {rate_cap!r}, accelerations {accel_up!r}, {accel_down!r} "
                         f"and duration {duration!r}")
    t1 = rate / accel_up
    s1 = 0.5 * rate * t1
    cruise = max((1.0 - rate * rate * h) / rate, 0.0)
    t2 = t1 + cruise
    s2 = s1 + rate * cruise
    total = t2 + rate / accel_down
    return _Profile(((0.0, 0.0, 0.0, accel_up), (t1, s1, rate, 0.0), (t2, s2, rate, -accel_down)), total)


def _blend(t: float, tau: float) -> tuple[float, float]:
    """Blend shape b(t)/v0 and b'(t)/v0 for b(t) = v0·τ·ψ(t/τ), ψ(u) = u − u² + u³/3 on [0, 1], 1/3 after.

    ψ'(u) = (1 − u)²: starts at 1 (the old velocity), decays monotonically to 0 with zero slope, so the
    blend's velocity is continuous and its acceleration is too at u = 1.
    """
    if tau <= 0.0:
        return 0.0, 0.0
    if t >= tau:
        return tau / 3.0, 0.0
    u = t / tau
    w = 1.0 - u
    return tau * (u - u * u + u * u * u / 3.0), w * w


def _blend_many(times: FloatArray, tau: float) -> FloatArray:
    """b(t)/v0 of `_blend` at each of ``times`` (N,)."""
    if tau <= 0.0:
        return np.zeros(len(times))
    u = np.minimum(times / tau, 1.0)  # ψ(1) = 1/3: the blend's offset is complete from τ on
    blend: FloatArray = tau * (u - u * u + u * u * u / 3.0)
    return blend
