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
    #: The LoadCell frame's SensorFault bit: the sensor says its reading is not to be trusted
    #: (a healthy load cell never sets it; :mod:`hil.faults.sensor` does).
    fault: bool = False
    #: The value is one this load cell cannot produce (outside its measuring range, or the
    #: DBC's), sent without the fault bit: a controller must notice it by the value alone.
    invalid: bool = False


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
        #: The last sample's low-passed force and noise (before saturation and quantisation),
        #: for a fault that changes one of them (:mod:`hil.faults.sensor`).
        self.last_filtered_lbf = math.nan
        self.last_noise_lbf = 0.0

    def sample(self, t_s: float, true_force_n: float) -> LoadCellReading:
        """The reading at ``t_s`` of a true reaction force ``true_force_n``."""
        profile = self.profile
        force_lbf = n_to_lbf(true_force_n)
        if self._filtered_lbf is None:
            self._filtered_lbf = force_lbf
        else:
            self._filtered_lbf += self._alpha * (force_lbf - self._filtered_lbf)
        motors = profile.noise.motors_running(t_s)
        noise = self.noise.next_lbf(t_s, motors)
        self.last_filtered_lbf, self.last_noise_lbf = self._filtered_lbf, noise
        value, saturated = self.adc(self._filtered_lbf + noise)
        return LoadCellReading(t_s, value, saturated, motors)

    def adc(self, value_lbf: float) -> tuple[float, bool]:
        """What the ADC makes of ``value_lbf``: clipped to the measuring range (and whether it
        was), then quantised."""
        profile = self.profile
        saturated = not profile.range_min_lbf <= value_lbf <= profile.range_max_lbf
        if saturated:
            value_lbf = min(max(value_lbf, profile.range_min_lbf), profile.range_max_lbf)
        if profile.resolution_lbf:
            value_lbf = round(value_lbf / profile.resolution_lbf) * profile.resolution_lbf
        return value_lbf, saturated
