"""The load cell against the paper's Fig. 2 and its own settings."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hil.errors import ConfigError
from hil.sensors.loadcell import LoadCell
from hil.sensors.noise import NoiseSource, calibrate_ar1, ma_variance_ratio
from hil.sensors.profile import LoadCellProfile, NoiseProfile
from hil.units import lbf_to_n

LONG_RUN = 200_000  # 5.5 hours at 10 Hz: the sampling error of σ is ~0.3 %


def moving_average_reduction(x: np.ndarray, window: int = 20) -> float:
    averaged = np.convolve(x, np.ones(window) / window, mode="valid")
    return 1.0 - averaged.std() / x.std()


def test_calibration_solves_the_published_figures():
    ar1 = calibrate_ar1(2.19, 20, 0.563)
    # The notes' derived values, reached by the calibration rather than pasted in.
    assert ar1.phi == pytest.approx(0.619, abs=0.002)
    assert ar1.innovation_sigma_lbf == pytest.approx(1.72, abs=0.01)
    assert 1 - np.sqrt(ma_variance_ratio(ar1.phi, 20)) == pytest.approx(0.563, abs=1e-9)
    # White noise: the textbook 1 − 1/√20.
    assert 1 - np.sqrt(ma_variance_ratio(0.0, 20)) == pytest.approx(0.776, abs=0.001)


def test_calibration_refuses_an_unreachable_target():
    with pytest.raises(ConfigError, match="ma_reduction"):
        calibrate_ar1(2.19, 20, 0.999)


def test_paper_profile_reproduces_fig_2_from_a_fixed_seed():
    noise = NoiseSource(NoiseProfile(), 10.0, np.random.default_rng(2013))
    x = noise.take(LONG_RUN)
    assert x.std() == pytest.approx(2.19, rel=0.02)
    assert moving_average_reduction(x) == pytest.approx(0.563, abs=0.015)


def test_white_noise_does_not_reproduce_fig_2():
    noise = NoiseSource(NoiseProfile(model="white"), 10.0, np.random.default_rng(2013))
    x = noise.take(LONG_RUN)
    assert x.std() == pytest.approx(2.19, rel=0.02)
    assert moving_average_reduction(x) == pytest.approx(0.776, abs=0.015)
    assert moving_average_reduction(x) - 0.563 > 0.15


def test_loadcell_readings_keep_fig_2_through_quantisation_and_low_pass():
    cell = LoadCell(LoadCellProfile(), np.random.default_rng(5))
    readings = np.array(
        [cell.sample(k * 0.1, lbf_to_n(30.0)).force_lbf for k in range(50_000)]
    )
    assert readings.mean() == pytest.approx(30.0, abs=0.1)
    assert readings.std() == pytest.approx(2.19, rel=0.03)
    assert moving_average_reduction(readings) == pytest.approx(0.563, abs=0.02)
    assert np.allclose(readings, np.round(readings / 0.01) * 0.01)


def test_same_seed_same_readings_other_seed_other_readings():
    def run(seed):
        cell = LoadCell(LoadCellProfile(), np.random.default_rng(seed))
        return [cell.sample(k * 0.1, 100.0).force_lbf for k in range(500)]

    assert run(1) == run(1)
    assert run(1) != run(2)


def test_emi_appears_only_while_motors_run():
    profile = NoiseProfile(model="emi", motors_on_s=((1000.0, 2000.0),))
    x = NoiseSource(profile, 10.0, np.random.default_rng(3)).take(30_000)
    quiet, noisy = x[:10_000], x[10_000:20_000]
    assert quiet.std() == pytest.approx(2.19, rel=0.05)
    assert noisy.std() > 1.1 * quiet.std()
    assert np.abs(noisy).max() > np.abs(quiet).max() + 2.0  # the spikes
    spectrum = np.abs(np.fft.rfft(noisy - noisy.mean()))
    freqs = np.fft.rfftfreq(noisy.size, 0.1)
    assert freqs[np.argmax(spectrum)] == pytest.approx(1.7, abs=0.01)  # the strongest tone


def test_saturation_clips_and_flags():
    profile = dataclasses.replace(
        LoadCellProfile(), noise=NoiseProfile(sigma_lbf=0.0, model="white")
    )
    cell = LoadCell(profile, np.random.default_rng(0))
    reading = cell.sample(0.0, lbf_to_n(500.0))
    assert reading.saturated and reading.force_lbf == pytest.approx(200.0)
    inside = LoadCell(profile, np.random.default_rng(0)).sample(0.0, lbf_to_n(100.0))
    assert not inside.saturated and inside.force_lbf == pytest.approx(100.0)


def test_hardware_low_pass_is_a_first_order_lag():
    profile = dataclasses.replace(
        LoadCellProfile(lowpass_cutoff_hz=1.0), noise=NoiseProfile(sigma_lbf=0.0, model="white")
    )
    cell = LoadCell(profile, np.random.default_rng(0))
    cell.sample(0.0, 0.0)
    step = [cell.sample(0.1 * k, lbf_to_n(10.0)).force_lbf for k in range(1, 30)]
    alpha = 1 - np.exp(-2 * np.pi * 1.0 * 0.1)
    expected = 10.0 * (1 - (1 - alpha) ** np.arange(1, 30))
    assert np.allclose(step, expected, atol=0.006)
