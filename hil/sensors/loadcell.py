"""The load cell: samples the true reaction force and returns what the ADC would read.

Signal chain, per sample: true force → first-order hardware low-pass → + noise (as the ADC sees
it, see :mod:`hil.sensors.noise`) → saturation at the measuring range → quantisation.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from hil.sensors.noise import NoiseSource
from hil.sensors.profile import LoadCellProfile
from hil.units import n_to_lbf


class LoadCellReading(NamedTuple):
    """One sample as the controller will receive it."""

    t_s: float
    force_lbf: float
    saturated: bool
    motors_running: bool


class LoadCell:
    """A sampled, noisy, band-limited, quantised force sensor.

    Args:
        profile: the load cell's settings.
        rng: a seeded generator; the same seed gives the same readings.
    """

    def __init__(self, profile: LoadCellProfile, rng: np.random.Generator):
        self.profile = profile
        self.period_s = 1.0 / profile.sample_rate_hz
        self.noise = NoiseSource(profile.noise, profile.sample_rate_hz, rng)
        cutoff = profile.lowpass_cutoff_hz
        # Exact discretisation of a first-order lag sampled at the load cell's rate.
        self._alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff * self.period_s) if cutoff else 1.0
        self._filtered_lbf: float | None = None

    def sample(self, t_s: float, true_force_n: float) -> LoadCellReading:
        """The reading at ``t_s`` of a true reaction force ``true_force_n``."""
        profile = self.profile
        force_lbf = n_to_lbf(true_force_n)
        if self._filtered_lbf is None:
            self._filtered_lbf = force_lbf
        else:
            self._filtered_lbf += self._alpha * (force_lbf - self._filtered_lbf)
        motors = profile.noise.motors_running(t_s)
        value = self._filtered_lbf + self.noise.next_lbf(t_s, motors)
        saturated = not profile.range_min_lbf <= value <= profile.range_max_lbf
        if saturated:
            value = min(max(value, profile.range_min_lbf), profile.range_max_lbf)
        if profile.resolution_lbf:
            value = round(value / profile.resolution_lbf) * profile.resolution_lbf
        return LoadCellReading(t_s, value, saturated, motors)
