"""Load-cell noise: calibrated coloured noise, white noise and motor interference.

The paper's Fig. 2 shows σ = 2.19 lbf on a constant force, and a 20-sample moving average that cuts
σ by only 56.3 % where white noise would lose 77.6 %: the noise is correlated. A first-order
autoregressive process x[k] = φ·x[k−1] + e[k] has, for an N-sample mean,

    σ_N² / σ² = (1/N)·[1 + 2·Σ_{k=1}^{N−1} (1 − k/N)·φ^k]

so :func:`calibrate_ar1` solves that for φ from the two published figures, and the innovation σ_e
follows from σ² = σ_e² / (1 − φ²). The profile describes the noise as the ADC sees it, after the
hardware low-pass, because that is what Fig. 2 measured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hil.errors import ConfigError
from hil.sensors.profile import NoiseProfile

#: Samples drawn from the generator at a time: keeps the per-sample cost low.
_BLOCK = 4096


def ma_variance_ratio(phi: float, window: int) -> float:
    """σ_N²/σ² of an ``window``-sample moving average of an AR(1) process with pole ``phi``."""
    k = np.arange(1, window)
    return float((1.0 + 2.0 * np.sum((1.0 - k / window) * phi**k)) / window)


@dataclass(frozen=True)
class Ar1Parameters:
    """A calibrated AR(1) noise process."""

    phi: float
    innovation_sigma_lbf: float
    sigma_lbf: float


def calibrate_ar1(sigma_lbf: float, window: int, ma_reduction: float) -> Ar1Parameters:
    """The AR(1) process whose σ is ``sigma_lbf`` and whose ``window``-sample moving average
    reduces σ by the fraction ``ma_reduction``.

    Raises:
        ConfigError: if no stationary AR(1) process gives that reduction.
    """
    target = (1.0 - ma_reduction) ** 2
    lo, hi = -0.999, 0.999
    if not ma_variance_ratio(lo, window) <= target <= ma_variance_ratio(hi, window):
        best = 1.0 - math.sqrt(ma_variance_ratio(lo, window))
        worst = 1.0 - math.sqrt(ma_variance_ratio(hi, window))
        raise ConfigError(
            f"no AR(1) noise gives a {window}-sample moving-average reduction of "
            f"{ma_reduction:g}; expected between {worst:.4f} and {best:.4f}",
            field="noise.ma_reduction",
        )
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if ma_variance_ratio(mid, window) < target:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-13:
            break
    phi = 0.5 * (lo + hi)
    return Ar1Parameters(
        phi=phi, innovation_sigma_lbf=sigma_lbf * math.sqrt(1.0 - phi * phi), sigma_lbf=sigma_lbf
    )


class NoiseSource:
    """Draws one noise value per load-cell sample from a seeded generator.

    Args:
        profile: the noise profile.
        sample_rate_hz: the load cell's sample rate (tones are placed in time with it).
        rng: the generator; the same seed gives the same noise, sample for sample.
    """

    def __init__(self, profile: NoiseProfile, sample_rate_hz: float, rng: np.random.Generator):
        self.profile = profile
        self._rng = rng
        self._dt_s = 1.0 / sample_rate_hz
        if profile.model == "white":
            self.ar1 = Ar1Parameters(0.0, profile.sigma_lbf, profile.sigma_lbf)
        else:
            self.ar1 = calibrate_ar1(profile.sigma_lbf, profile.ma_window, profile.ma_reduction)
        self._emi = profile.model == "emi"
        self._spike_probability = min(1.0, profile.spike_rate_per_s * self._dt_s)
        self._tone_phases = (
            rng.uniform(0.0, 2.0 * math.pi, len(profile.tones)) if self._emi else np.empty(0)
        )
        # Start in the stationary distribution: no warm-up transient to discard.
        self._state_lbf = float(rng.standard_normal()) * self.ar1.sigma_lbf
        self._block: list[float] = []
        self._spikes: list[float] = []
        self._index = _BLOCK

    def _refill(self) -> None:
        self._block = (self._rng.standard_normal(_BLOCK) * self.ar1.innovation_sigma_lbf).tolist()
        if self._emi:
            hit = self._rng.random(_BLOCK) < self._spike_probability
            size = self._rng.uniform(0.5, 1.0, _BLOCK) * self._rng.choice((-1.0, 1.0), _BLOCK)
            self._spikes = np.where(hit, size * self.profile.spike_amplitude_lbf, 0.0).tolist()
        self._index = 0

    def next_lbf(self, t_s: float, motors_running: bool = True) -> float:
        """The noise of the sample taken at ``t_s``."""
        if self._index >= _BLOCK:
            self._refill()
        self._state_lbf = self.ar1.phi * self._state_lbf + self._block[self._index]
        value = self._state_lbf
        if self._emi and motors_running:
            value += self._spikes[self._index]
            for (freq_hz, amplitude_lbf), phase in zip(
                self.profile.tones, self._tone_phases, strict=True
            ):
                value += amplitude_lbf * math.sin(2.0 * math.pi * freq_hz * t_s + phase)
        self._index += 1
        return value

    def take(self, count: int, t0_s: float = 0.0) -> np.ndarray:
        """``count`` consecutive samples starting at ``t0_s`` (for analysis and tests)."""
        profile = self.profile
        return np.array(
            [
                self.next_lbf(t, profile.motors_running(t))
                for t in t0_s + self._dt_s * np.arange(count)
            ]
        )
