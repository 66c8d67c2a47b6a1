"""Load-cell and noise settings, as typed and validated plain data (part of a plant profile)."""

from __future__ import annotations

from dataclasses import dataclass, field

from hil.config import spec
from hil.errors import ConfigError

#: The latest time a profile or scenario may name: a week, the longest scenario.
MAX_TIME_S = 7 * 24 * 3600.0


@dataclass(frozen=True)
class NoiseProfile:
    """What the load cell's signal carries besides the force.

    Models:
        ``paper``: coloured noise calibrated to the paper's Fig. 2: standard deviation
        ``sigma_lbf`` and a ``ma_window``-sample moving average that reduces it by only
        ``ma_reduction`` (0.563 in the paper, where white noise would give 0.776).
        ``white``: Gaussian white noise of ``sigma_lbf``.
        ``emi``: the ``paper`` noise plus motor interference (``tones`` and ``spikes``) while the
        motors run (``motors_on_s`` intervals; empty means always).
    """

    model: str = spec("paper", choices=("paper", "white", "emi"))
    sigma_lbf: float = spec(2.19, ge=0.0, le=1000.0)
    ma_window: int = spec(20, ge=2, le=10_000)
    ma_reduction: float = spec(0.563, gt=0.0, lt=1.0)
    tones: tuple[tuple[float, float], ...] = spec(
        ((1.7, 0.8), (3.3, 0.5)), doc="(frequency_hz, amplitude_lbf) pairs; emi only"
    )
    spike_rate_per_s: float = spec(0.2, ge=0.0, le=1000.0)
    spike_amplitude_lbf: float = spec(8.0, ge=0.0, le=1000.0)
    motors_on_s: tuple[tuple[float, float], ...] = spec(
        (), doc="(start_s, end_s) intervals in which the motors run; emi only"
    )

    def validate(self) -> None:
        for i, (freq_hz, amplitude_lbf) in enumerate(self.tones):
            if not (0.0 < freq_hz <= 100_000.0 and 0.0 <= amplitude_lbf <= 1000.0):
                raise ConfigError(
                    f"got ({freq_hz:g}, {amplitude_lbf:g}); expected 0 < frequency_hz <= 100000 "
                    "and 0 <= amplitude_lbf <= 1000",
                    field=f"tones[{i}]",
                )
        for i, (start_s, end_s) in enumerate(self.motors_on_s):
            if not 0.0 <= start_s < end_s <= MAX_TIME_S:
                raise ConfigError(
                    f"got ({start_s:g}, {end_s:g}); expected 0 <= start_s < end_s <= "
                    f"{MAX_TIME_S:g}",
                    field=f"motors_on_s[{i}]",
                )

    def motors_running(self, t_s: float) -> bool:
        """Whether the motors run at ``t_s`` (always, when no intervals are given)."""
        if not self.motors_on_s:
            return True
        return any(start <= t_s < end for start, end in self.motors_on_s)


@dataclass(frozen=True)
class LoadCellProfile:
    """The load cell and its conditioning electronics."""

    sample_rate_hz: float = spec(10.0, gt=0.0, le=10_000.0)
    lowpass_cutoff_hz: float = spec(
        5.0, ge=0.0, le=100_000.0, doc="first-order hardware low-pass on the force; 0 turns it off"
    )
    resolution_lbf: float = spec(0.01, ge=0.0, le=10.0, doc="quantisation step; 0 for none")
    range_min_lbf: float = spec(-50.0, ge=-100_000.0, le=100_000.0)
    range_max_lbf: float = spec(200.0, ge=-100_000.0, le=100_000.0)
    noise: NoiseProfile = field(default_factory=NoiseProfile)

    def validate(self) -> None:
        if self.range_min_lbf >= self.range_max_lbf:
            raise ConfigError(
                f"range_min_lbf = {self.range_min_lbf:g} must be below "
                f"range_max_lbf = {self.range_max_lbf:g}",
                field="range_min_lbf",
            )
