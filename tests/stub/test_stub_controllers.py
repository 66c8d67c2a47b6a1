"""The controllers: Kalman filter against filterpy, the moving average's lag, bang-bang."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from hypothesis import given
from hypothesis import strategies as st

from firmware_stub.controllers import (
    KalmanEstimator,
    MovingAverageEstimator,
    bang_bang,
    make_estimator,
)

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
