"""The drives' potentiometers as the STM32's 12-bit ADC sees them: linear, offset, quantised and noisy."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from service.calibration import Calibration

__all__ = ["Potentiometers"]


class Potentiometers:
    """Six pots read by one ADC.

    A reading is ``round(offset + gain * angle + noise)``, clipped to the ADC range; the offsets and gains are
    those of `calibration`, so the shipped calibration file converts the readings back exactly (up to noise).

    Args:
        calibration: per-channel offset and gain the pots really have.
        noise_counts: rms of the Gaussian ADC noise, counts.
        rng: the random source (seeded by the caller so runs repeat).
    """

    def __init__(self, calibration: Calibration, noise_counts: float, rng: np.random.Generator) -> None:
        if not noise_counts >= 0.0:
            raise ValueError(f"noise_counts must be >= 0, got {noise_counts!r}")
        self.calibration = calibration
        self.noise_counts = noise_counts
        self._rng = rng

    def read(self, angles: npt.ArrayLike) -> tuple[int, ...]:
        """One ADC conversion of all channels for the true drive angles (6,) rad; counts."""
        cal = self.calibration
        ideal = cal.offset + cal.gain * np.asarray(angles, dtype=np.float64)
        noisy = ideal + self._rng.normal(0.0, self.noise_counts, ideal.shape) if self.noise_counts else ideal
        counts = np.clip(np.rint(noisy), 0, cal.full_scale).astype(np.int64)
        return tuple(int(c) for c in counts)
