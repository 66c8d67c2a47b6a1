"""Figs. 5-6: the two filters on a noisy square wave, open loop, through the controller on the bus.

The bench plays the load cell of the paper's open-loop simulation: a 30 lbf square wave whose true
force follows each step at the valves' 6 lbf/s, plus zero-mean Gaussian white noise of
σ = 2.19 lbf (Fig. 2), and the setpoint with it. The frames do not depend on the answers (open
loop), so the same stimulus goes to the firmware stub or to a real board. What is judged is the
estimate each ValveCmd carries back: the moving average lags the true force by (N - 1)/2 samples,
0.95 s (eq. 1); the Kalman filter, predicting with its own valve commands, has no such lag.
"""

from __future__ import annotations

import numpy as np
import pytest
from paper_signals import (
    MA_DELAY_S,
    PAPER_SIGMA_LBF,
    SAMPLE_PERIOD_S,
    bench_frames,
    edges,
    lag_s,
    square_wave,
)

#: Three steps (45 -> 15 lbf at 52.5 s, back at 105 s, down again at 157.5 s), each settled.
DURATION_S = 165.0
DEADBAND_LBF = 1.25
#: After a step: the 5 s ramp and the moving average's 2 s window behind it.
STEP_WINDOW_S = 6.5
#: While holding: from 15 s after a step to the next one.
HOLD_AFTER_S = 15.0


@pytest.fixture
def square_wave_through(hil_link, hil_options):
    """Play the square wave to a controller; return (t, setpoint, truth, playback)."""

    def play(controller: str):
        t = np.round(np.arange(0.0, DURATION_S, SAMPLE_PERIOD_S), 6)
        setpoint, truth = square_wave(t)
        noise = np.random.default_rng(hil_options.seed).normal(0.0, PAPER_SIGMA_LBF, t.size)
        with hil_link(controller, deadband_lbf=DEADBAND_LBF) as link:
            frames = bench_frames(link.codec, t, truth + noise, setpoint, DEADBAND_LBF)
            return t, setpoint, truth, link.play(frames)

    return play


def judge(hil_measure, t, setpoint, truth, playback):
    """The checks both filters must meet; returns the estimate's lag."""
    assert hil_measure("playback.missed_replies", playback.missed, "count", at_most=0,
                       detail="LoadCell frames the controller did not answer")
    steps = edges(t, setpoint)
    lag = lag_s(t, truth, playback.estimate_lbf, [(e, e + STEP_WINDOW_S) for e in steps])
    holding = np.zeros(t.size, dtype=bool)
    for start, stop in zip([0.0, *steps], [*steps, t[-1]], strict=True):
        holding |= (t >= start + HOLD_AFTER_S) & (t < stop)
    error = playback.estimate_lbf[holding] - truth[holding]
    # The paper's requirement (Fig. 2): the estimate within ±1 lbf (one σ) of the true force.
    assert hil_measure("estimate.hold_rms_error_lbf", float(np.sqrt(np.mean(error**2))), "lbf",
                       at_most=1.0, detail="estimate − true force while holding")
    return lag


@pytest.mark.stub
def test_moving_average_estimate_lags_the_true_force_by_eq1(square_wave_through, hil_measure):
    t, setpoint, truth, playback = square_wave_through("ma")
    lag = judge(hil_measure, t, setpoint, truth, playback)
    assert hil_measure("estimate.lag_error_s", abs(lag - MA_DELAY_S), "s", at_most=0.1,
                       detail=f"lag {lag:.2f} s on the steps, against eq. 1's {MA_DELAY_S} s")


def test_kalman_estimate_has_no_such_lag(square_wave_through, hil_measure):
    t, setpoint, truth, playback = square_wave_through("kf")
    lag = judge(hil_measure, t, setpoint, truth, playback)
    assert hil_measure("estimate.lag_s", abs(lag), "s", at_most=0.3,
                       detail=f"lag {lag:.2f} s on the steps (the moving average's: 0.95 s)")
