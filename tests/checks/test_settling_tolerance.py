"""Settling allows for what the load cell can resolve, and for nothing else.

A bang-bang controller stops where its estimate crosses the band edge, so the true force comes to
rest outside the band by the estimate's error about as often as inside. The settling check allows
for the error of the best estimate the run's own sensor permits in the settling time; a
noise-free sensor gets no allowance, and overshoot and time in band stay on the band itself.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.checks import Outcome, evaluate
from hil.checks.builder import RecordBuilder
from hil.checks.stability import (
    RESOLUTION_COVERAGE,
    RESOLUTION_WINDOW_S,
    all_hold_stats,
    hold_stats,
    holds,
    resolvable_error_lbf,
)
from hil.runner.run import RunOptions, run_bench
from hil.sensors.noise import calibrate_ar1, ma_variance_ratio
from hil.trace import TraceRow

T = 0.1
SIGMA = 2.19  # the paper's load cell, Fig. 2


def record(true, measured=None, deadband=2.5):
    """A record of ``true`` force, sensed as ``measured`` (default: exactly); the setpoint
    steps from 45 to 15 lbf at sample 100."""
    true = np.asarray(true, dtype=float)
    measured = true if measured is None else np.asarray(measured, dtype=float)
    sp = np.where(np.arange(true.size) < 100, 45.0, 15.0)
    builder = RecordBuilder("fast", T, 2.0, 30.0)
    for k in range(true.size):
        builder.add_row(TraceRow(k * T, sp[k], deadband, true[k], measured[k], measured[k],
                                 False, False, False, 60.0, 2.0, 0.000855, 1e-3, 0.0))
    builder.heartbeats.extend(k * T for k in range(0, true.size, 10))
    return builder.build(true.size * T)


def ar1_noise(n: int, seed: int = 0) -> np.ndarray:
    ar1 = calibrate_ar1(SIGMA, 20, 0.563)
    rng = np.random.default_rng(seed)
    e = rng.normal(0.0, ar1.innovation_sigma_lbf, n)
    x = np.empty(n)
    x[0] = rng.normal(0.0, SIGMA)
    for k in range(1, n):
        x[k] = ar1.phi * x[k - 1] + e[k]
    return x


def test_the_allowance_is_the_sensor_error_of_a_15_s_mean():
    window = round(RESOLUTION_WINDOW_S / T)
    ar1 = calibrate_ar1(SIGMA, 20, 0.563)
    expected = RESOLUTION_COVERAGE * SIGMA * math.sqrt(ma_variance_ratio(ar1.phi, window))
    assert expected == pytest.approx(0.73, abs=0.01)
    true = np.full(20_000, 15.0)
    got = resolvable_error_lbf(record(true, true + ar1_noise(true.size)))
    assert got == pytest.approx(expected, rel=0.1)
    # White noise of the same sigma is resolved twice as well: the colour is what costs.
    white = np.random.default_rng(1).normal(0.0, SIGMA, true.size)
    assert resolvable_error_lbf(record(true, true + white)) == pytest.approx(
        RESOLUTION_COVERAGE * SIGMA / math.sqrt(window), rel=0.1)


def test_no_allowance_for_a_perfect_sensor_an_offset_or_too_little_data():
    true = np.full(3150, 15.0)
    assert resolvable_error_lbf(record(true)) == 0.0
    assert resolvable_error_lbf(record(true, true + 3.0)) == pytest.approx(0.0, abs=1e-9)
    short = np.full(299, 15.0)  # under two 15 s windows
    assert resolvable_error_lbf(record(short, short + ar1_noise(short.size))) == 0.0


def resting_outside(outside_lbf: float, rest_s: float = 20.0) -> np.ndarray:
    """45 -> 15 lbf at sample 100 (band 12.5..17.5), ramp 6 lbf/s, rest ``outside_lbf`` above
    the band edge for ``rest_s``, then step into the band and stay: 60 s in all."""
    rest = 17.5 + outside_lbf
    ramp = np.arange(45.0, rest, -0.6)
    n_rest = round(rest_s / T)
    tail = 600 - 100 - ramp.size - n_rest
    return np.concatenate([np.full(100, 45.0), ramp, np.full(n_rest, rest), np.full(tail, 16.9)])


@pytest.mark.parametrize("outside_lbf", [0.3, 0.6])
def test_resting_within_what_the_sensor_resolves_has_settled(outside_lbf):
    true = resting_outside(outside_lbf)
    noisy = record(true, true + ar1_noise(true.size, seed=3))
    tol = resolvable_error_lbf(noisy)
    assert outside_lbf < tol < 1.0
    m = {x.name: x for x in evaluate(noisy)}
    settle = m["stability.max_settling_time_s"]
    assert settle.outcome is Outcome.PASS and settle.value < 8.0, settle.summary()
    # The same true force seen by a perfect sensor: the controller could have known, no allowance.
    exact = {x.name: x for x in evaluate(record(true))}["stability.max_settling_time_s"]
    assert exact.outcome is Outcome.FAIL and exact.value > 20.0


def test_resting_beyond_what_the_sensor_resolves_still_fails():
    true = resting_outside(1.2)  # a controller 1.2 lbf off: more than its sensor excuses
    noisy = record(true, true + ar1_noise(true.size, seed=3))
    assert resolvable_error_lbf(noisy) < 1.2
    settle = {x.name: x for x in evaluate(noisy)}["stability.max_settling_time_s"]
    assert settle.outcome is Outcome.FAIL and settle.value > 20.0


def test_time_in_band_and_overshoot_are_still_judged_on_the_band_itself():
    # Resting 0.5 lbf outside for the whole hold: settled within the allowance, but never in
    # the band, so time in band fails.
    true = np.concatenate([np.full(100, 45.0), np.arange(45.0, 18.0, -0.6), np.full(400, 18.0)])
    noisy = record(true, true + ar1_noise(true.size, seed=4))
    m = {x.name: x for x in evaluate(noisy)}
    assert m["stability.max_settling_time_s"].outcome is Outcome.PASS
    assert m["stability.min_time_in_band"].outcome is Outcome.FAIL
    stats = all_hold_stats(noisy, noisy.force_true_lbf)
    assert stats[-1].entered_at is None and stats[-1].settle_tolerance_lbf > 0.5
    # Overshoot has its own limit, measured from the band edge, whatever the sensor.
    hold = holds(noisy)[-1]
    under = true.copy()
    under[200:230] = 16.0  # into the band, then 1.5 lbf beyond its far edge
    under[230:260] = 11.0
    over = hold_stats(hold, under, noisy.fill, noisy.vent, T, settle_tolerance_lbf=0.7)
    assert over.overshoot_lbf == pytest.approx(1.5)
    with pytest.raises(ValueError, match="tolerance"):
        hold_stats(hold, true, noisy.fill, noisy.vent, T, settle_tolerance_lbf=-1.0)


def test_the_kalman_controllers_late_correction_is_no_settling_failure():
    # The case: seed 16 at ±2.5. After the step at 262.5 s the true force stops at
    # 18.0 lbf, 0.5 lbf outside the band, with the filter's estimate inside; a random walk of the
    # estimate triggers the correction 13.5 s later. It came to rest within what the load cell
    # resolves in 4.3 s; the old check said 17.8 s, a fail.
    result = run_bench(RunOptions(controller="kf", deadband_lbf=2.5, seed=16))
    record_ = result.loop.record
    t = record_.t_s
    rest = (t > 267.0) & (t < 280.0)
    assert np.all(record_.force_true_lbf[rest] > 17.5)  # it really was outside the band
    settle = result.check("stability.max_settling_time_s")
    assert settle.outcome is Outcome.PASS and settle.value < 8.0, settle.summary()
    assert result.passed, result.summary()


def test_the_controllers_own_estimate_gets_no_allowance():
    true = resting_outside(0.5)
    noisy = record(true, true + ar1_noise(true.size, seed=3))
    estimate = true.copy()  # a series other than the true force: judged on the band itself
    on_true = all_hold_stats(noisy, noisy.force_true_lbf)
    on_estimate = all_hold_stats(noisy, estimate)
    assert on_true[-1].settle_tolerance_lbf > 0.5
    assert on_estimate[-1].settle_tolerance_lbf == 0.0
    assert on_estimate[-1].settled_at > on_true[-1].settled_at + 150
    explicit = all_hold_stats(noisy, noisy.force_true_lbf, settle_tolerance_lbf=0.0)
    assert explicit[-1].settled_at == on_estimate[-1].settled_at
