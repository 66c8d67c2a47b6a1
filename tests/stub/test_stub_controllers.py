"""The controllers: Kalman filter against filterpy, the moving average's lag, bang-bang."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from hypothesis import given
from hypothesis import strategies as st

from firmware_stub.controllers import (
    MAX_WARMUP_SAMPLES,
    KalmanEstimator,
    MovingAverageEstimator,
    bang_bang,
    make_estimator,
    steady_state_variance,
    valve_command,
)
from hil.runner.run import RunOptions, run_bench

DT = 0.1  # the LoadCell cycle
RATE = 6.0  # lbf/s, fill and vent
SIGMA = 2.19  # the paper's load-cell noise, lbf


def test_kalman_agrees_with_filterpy_over_a_long_noisy_run():
    q, r, c_f, c_v = 0.001, 4.80, 6.0, 5.0  # unequal rates so a sign slip would show
    rng = np.random.default_rng(20240607)
    n = 20_000
    # valve commands: closed, fill or vent (never both), held for random stretches
    commands = np.repeat(rng.integers(0, 3, size=n // 25 + 1), 25)[:n]
    u_f, u_v = commands == 1, commands == 2
    truth = 40.0 + np.cumsum(-c_f * DT * u_f + c_v * DT * u_v + rng.normal(0, 0.05, n))
    z = truth + rng.normal(0, SIGMA, n)

    ours = KalmanEstimator(q=q, r=r, fill_rate_lbf_per_s=c_f, vent_rate_lbf_per_s=c_v, dt_s=DT)
    reference = KalmanFilter(dim_x=1, dim_z=1, dim_u=2)
    reference.F = np.array([[1.0]])
    reference.B = np.array([[-c_f * DT, c_v * DT]])
    reference.H = np.array([[1.0]])
    reference.Q = np.array([[q]])
    reference.R = np.array([[r]])
    ours.update(z[0])  # the first sample initialises: x0 = z0, P0 = r
    reference.x = np.array([[z[0]]])
    reference.P = np.array([[r]])

    worst_x = worst_p = 0.0
    for k in range(1, n):
        # the command in force over the interval that just ended
        estimate = ours.update(z[k], bool(u_f[k - 1]), bool(u_v[k - 1]))
        reference.predict(u=np.array([[float(u_f[k - 1])], [float(u_v[k - 1])]]))
        reference.update(np.array([[z[k]]]))
        worst_x = max(worst_x, abs(estimate - reference.x[0, 0]))
        worst_p = max(worst_p, abs(ours.variance - reference.P[0, 0]))
    assert worst_x < 1e-9
    assert worst_p < 1e-9
    # and it is a filter worth comparing: it tracks the truth far better than the raw samples
    assert np.std(z - truth) > 2.0
    assert abs(estimate - truth[-1]) < 2.0


def test_kalman_steady_state_gain_matches_the_paper_tuning():
    kf = KalmanEstimator()
    for _ in range(2000):
        kf.update(0.0)
    assert kf.gain == pytest.approx(0.0143, abs=0.0005)


def test_kalman_without_a_sample_predicts_only():
    kf = KalmanEstimator(fill_rate_lbf_per_s=6.0, vent_rate_lbf_per_s=4.0, dt_s=0.1, x0=10.0)
    assert kf.update(None, fill=True) == pytest.approx(10.0 - 0.6)
    assert kf.update(None, vent=True) == pytest.approx(10.0 - 0.6 + 0.4)
    assert kf.variance == pytest.approx(4.80 + 2 * 0.001)


def _square_wave_run(seed: int, periods: int = 12):
    """The paper's Fig. 5 set-up, open loop: valves drive a 30 lbf square wave, white noise."""
    fill_s, hold_s = 5.0, 47.5  # 5 s of valve at 6 lbf/s = 30 lbf, then hold: period 105 s
    per = [(0, hold_s), (1, fill_s), (0, hold_s), (2, fill_s)]
    commands = np.concatenate([np.full(round(s / DT), c) for c, s in per * periods])
    u_f, u_v = commands == 1, commands == 2
    # the truth at sample k reflects the valves over the interval before it
    step = -RATE * DT * u_f + RATE * DT * u_v
    truth = 50.0 + np.concatenate([[0.0], np.cumsum(step[:-1])])
    rng = np.random.default_rng(seed)
    z = truth + rng.normal(0.0, SIGMA, truth.size)
    return truth, z, u_f, u_v


def _run(estimator, z, u_f, u_v):
    out = np.empty_like(z)
    for k in range(z.size):
        before_f = bool(u_f[k - 1]) if k else False
        before_v = bool(u_v[k - 1]) if k else False
        out[k] = estimator.update(z[k], before_f, before_v)
    return out


def _delay_s(estimate, truth, skip: int) -> float:
    """The shift d (s) that best explains the estimate as the truth delayed: min mean square."""
    t = np.arange(truth.size) * DT
    grid = np.arange(-2.0, 3.0, 0.005)
    cost = [np.mean((estimate - np.interp(t - d, t, truth))[skip:] ** 2) for d in grid]
    return float(grid[int(np.argmin(cost))])


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_moving_average_lags_by_eq1_and_the_kalman_filter_does_not(seed):
    truth, z, u_f, u_v = _square_wave_run(seed)
    ma = _run(MovingAverageEstimator(20), z, u_f, u_v)
    kf = _run(KalmanEstimator(), z, u_f, u_v)
    skip = 300  # 30 s: the Kalman filter's start-up transient
    expected = (20 - 1) / 2 / 10  # eq. (1): 0.95 s
    assert _delay_s(ma, truth, skip) == pytest.approx(expected, abs=0.05)
    assert abs(_delay_s(kf, truth, skip)) < 0.1
    # the lag costs the moving average ~C*delay = 5.7 lbf on every ramp; not so the Kalman filter
    ramps = (u_f | u_v)[skip:]
    ma_error = np.abs(ma - truth)[skip:][ramps]
    kf_error = np.abs(kf - truth)[skip:][ramps]
    assert np.median(ma_error) == pytest.approx(RATE * expected, abs=1.0)
    assert np.median(kf_error) < 1.5


def test_moving_average_window_and_warm_up():
    ma = MovingAverageEstimator(3)
    assert math.isnan(ma.estimate)
    assert ma.update(3.0) == 3.0
    assert ma.update(6.0) == 4.5
    assert ma.update(None) == 4.5
    assert ma.update(9.0) == 6.0
    assert ma.update(12.0) == 9.0


@given(
    st.floats(-500, 500),
    st.floats(-500, 500),
    st.floats(0, 100),
)
def test_bang_bang_never_both_and_follows_the_sign_convention(estimate, setpoint, deadband):
    fill, vent = bang_bang(estimate, setpoint, deadband)
    assert not (fill and vent)
    error = estimate - setpoint
    assert fill == (error > deadband)  # too heavy -> fill
    assert vent == (error < -deadband)  # too light -> vent


def test_bang_bang_edges_and_nan():
    assert bang_bang(11.25, 10.0, 1.25) == (False, False)  # on the edge: closed
    assert bang_bang(11.26, 10.0, 1.25) == (True, False)
    assert bang_bang(8.7, 10.0, 1.25) == (False, True)
    assert bang_bang(math.nan, 10.0, 1.25) == (False, False)
    with pytest.raises(ValueError, match="deadband"):
        bang_bang(0.0, 0.0, -1.0)


def test_make_estimator_and_bad_parameters():
    assert isinstance(make_estimator("ma", ma_window=5), MovingAverageEstimator)
    kf = make_estimator("kf", kf_fill_rate_lbf_per_s=4.5, dt_s=0.1)
    assert isinstance(kf, KalmanEstimator) and kf.fill_rate_lbf_per_s == 4.5
    with pytest.raises(ValueError, match="'ma'"):
        make_estimator("pid")
    with pytest.raises(ValueError, match="r out of range"):
        KalmanEstimator(r=0.0)
    with pytest.raises(ValueError, match="at least 1"):
        MovingAverageEstimator(0)


def test_steady_state_variance_is_the_fixed_point_of_eqs_9_and_10():
    kf = KalmanEstimator()
    for _ in range(5000):
        kf.update(0.0)
    assert steady_state_variance(0.001, 4.80) == pytest.approx(kf.variance, rel=1e-9)
    assert steady_state_variance(0.0, 4.80) == 0.0


def test_kalman_converges_near_its_steady_state_and_not_before():
    kf = KalmanEstimator()
    assert not kf.converged  # no sample yet
    samples = 0
    while not kf.converged:
        kf.update(45.0)
        samples += 1
        assert samples < 1000
    # Within a factor 2 of the steady-state variance: 39 samples (3.8 s) with the paper's q, r,
    # by which time the white-noise standard deviation of the estimate is 0.37 lbf, not 2.19.
    assert samples == 39
    assert kf.variance <= 2 * steady_state_variance(0.001, 4.80) < kf.variance + 0.01
    kf.reset()
    assert not kf.converged


def test_kalman_without_process_noise_still_converges():
    kf = KalmanEstimator(q=0.0)
    for _ in range(MAX_WARMUP_SAMPLES + 1):
        kf.update(0.0)
    assert kf.converged


def test_a_long_sensor_fault_takes_the_kalman_filter_back_to_unconverged():
    # Prediction alone grows the variance by q a sample: 100 s without a usable sample and
    # the estimate is no longer fit to act on.
    kf = KalmanEstimator()
    for _ in range(200):
        kf.update(45.0)
    assert kf.converged
    for _ in range(1000):
        kf.update(None)
    assert not kf.converged


def test_valve_command_keeps_both_valves_closed_until_the_filter_has_converged():
    kf = KalmanEstimator()
    kf.update(40.0)  # one sample 5 lbf light of a 45 lbf setpoint: bang-bang would vent
    assert bang_bang(kf.estimate, 45.0, 1.25) == (False, True)
    assert valve_command(kf, 45.0, 1.25) == (False, False)
    while not kf.converged:
        kf.update(40.0)
    assert valve_command(kf, 45.0, 1.25) == (False, True)
    ma = MovingAverageEstimator(20)
    assert valve_command(ma, 45.0, 1.25) == (False, False)  # nothing yet
    ma.update(40.0)
    assert valve_command(ma, 45.0, 1.25) == (False, True)  # the moving average acts at once


@pytest.mark.parametrize("seed", [8, 14, 22])
def test_the_kalman_controller_does_not_overshoot_on_its_first_samples(seed):
    # Closed loop, the paper's plant at ±1.25 lbf. Acting on its first sample, the filter vented
    # or filled on noise and overshot by 1.15-2.35 lbf in the first second on these seeds.
    result = run_bench(RunOptions(controller="kf", deadband_lbf=1.25, seed=seed))
    record = result.loop.record
    assert not (record.fill[:38] | record.vent[:38]).any()
    assert result.check("stability.max_overshoot_lbf").value <= 0.5, result.summary()
    assert result.passed, result.summary()


def _resting_outside(record):
    """Per step hold: how far (lbf) and how long (s) the true force was outside the band with
    both valves closed, from the hold's first valve opening on."""
    out = []
    for start, stop in zip(*_step_holds(record), strict=True):
        acting = (record.fill | record.vent)[start:stop]
        first = int(np.argmax(acting))
        x = record.force_true_lbf[start + first : stop]
        sp, band = record.setpoint_lbf[start], record.deadband_lbf[start]
        beyond = np.where(~acting[first:], np.abs(x - sp) - band, 0.0)
        out.append((max(float(beyond.max()), 0.0), float(np.count_nonzero(beyond > 0)) * DT))
    return out


def _step_holds(record):
    edges = np.flatnonzero(np.diff(record.setpoint_lbf) != 0) + 1
    return edges, np.append(edges[1:], record.samples)


@pytest.mark.slow
def test_finding_the_kalman_controllers_true_force_rests_just_outside_the_band():
    # The paper's design, kept as a finding (docs/checks.md): bang-bang closes the valve where
    # the estimate enters the band, and the paper's filter carries a slowly changing estimate
    # error of about 0.37 lbf, so after many steps the true force rests just outside the band
    # with the estimate inside, until the estimate drifts across the edge. 25 seeds at ±1.25.
    rests, errors = [], []
    for seed in range(25):
        result = run_bench(RunOptions(controller="kf", deadband_lbf=1.25, seed=seed))
        assert result.passed, (seed, result.summary())
        record = result.loop.record
        rests += _resting_outside(record)
        errors.append(np.std((record.estimate_lbf - record.force_true_lbf)[200:]))
    outside = [r for r in rests if r[1] > 0]
    print(f"\nresting outside the band after {len(outside)} of {len(rests)} steps, by at most "
          f"{max(lbf for lbf, _ in outside):.2f} lbf, for up to {max(s for _, s in outside):.1f} s;"
          f" estimate error sd {np.mean(errors):.2f} lbf")
    assert len(rests) == 125
    assert len(outside) > 50  # 66 of 125 when measured
    assert max(lbf for lbf, _ in outside) < 1.0  # 0.61 lbf
    assert 10.0 < max(s for _, s in outside) < 15.0  # 13.7 s (seed 20)
    # The estimate's error is about the 15 s standard error of the load cell itself (0.37 lbf,
    # half the settling allowance): no estimator does much better within the settling time.
    assert float(np.mean(errors)) == pytest.approx(0.37, abs=0.04)
