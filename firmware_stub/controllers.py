"""The controllers under test: two estimators and the bang-bang valve logic. Pure: no I/O, no clock.

Everything here is in the reaction-force domain, in lbf: the load cell measures the force of the
vehicle on the seabed, F_R = F_W - F_B. Opening the fill valve adds air, so buoyancy rises and
the reaction force falls; opening the vent valve does the opposite.

Sign convention: ``error = estimate - setpoint``. Too heavy (error above +deadband) -> Fill;
too light (error below -deadband) -> Vent; inside the band both closed; never both open.

An estimator's :meth:`update` takes the new sample ``z`` (or None when the sample is unusable)
and the valve command that was in force over the interval that just ended: the Kalman filter
predicts with it, the moving average ignores it.

The controller acts only on an estimator that has :attr:`converged` (see :func:`valve_command`);
until then both valves stay closed. The Kalman filter converges when its variance nears its
steady state: started on one sample and acting at once, it opened a valve on noise and, at
±1.25 lbf, overshot before it had learnt anything (docs/checks.md has the figures). The moving
average acts from its first sample.
"""

from __future__ import annotations

import math
from collections import deque

#: The paper's tuning (Section IV.B.2): r = sigma^2 of the load cell, q chosen in simulation.
PAPER_Q_LBF2 = 0.001
PAPER_R_LBF2 = 4.80
#: Model rates that reproduce the paper's outcome (see the domain notes); the paper does not
#: publish its own.
DEFAULT_FILL_RATE_LBF_PER_S = 6.0
DEFAULT_VENT_RATE_LBF_PER_S = 6.0
#: The LoadCell cycle of fixtures/vbs.dbc (10 Hz); the node passes the DBC's value.
DEFAULT_DT_S = 0.1
#: The Kalman filter counts as converged once its variance is within this factor of its steady
#: state (a standard deviation within 1.4x): from the 39th sample (3.8 s) with the paper's q, r.
CONVERGED_VARIANCE_FACTOR = 2.0
#: ...or once its variance is as low as this many samples' mean would make it, whichever comes
#: first: with q = 0 the filter has no steady state and would otherwise never act.
MAX_WARMUP_SAMPLES = 100


def steady_state_variance(q: float, r: float) -> float:
    """The scalar filter's steady-state variance after the correction (eq. 10's fixed point).

    With ``M = P + q`` the prior, ``P = M r / (M + r)`` gives ``M**2 - q M - q r = 0``.
    """
    prior = (q + math.sqrt(q * q + 4.0 * q * r)) / 2.0
    return prior * r / (prior + r)


class MovingAverageEstimator:
    """The mean of the last ``n`` samples (the paper's N = 20), and a delay of (N-1)/2 samples.

    Until ``n`` samples have arrived it averages those it has. ``None`` samples are skipped.
    """

    def __init__(self, n: int = 20):
        if n < 1:
            raise ValueError(f"moving average window must be at least 1 sample, got {n}")
        self.n = n
        self._window: deque[float] = deque(maxlen=n)
        self.estimate = math.nan

    @property
    def converged(self) -> bool:
        """True from the first sample: the moving average acts on the mean of what it has, as it
        always has here (its failures at narrow bands are its lag's limit cycle, not its start)."""
        return not math.isnan(self.estimate)

    def update(self, z_lbf: float | None, fill: bool = False, vent: bool = False) -> float:
        """Take one sample and return the new estimate (the valve state is not used)."""
        if z_lbf is not None:
            self._window.append(float(z_lbf))
            self.estimate = sum(self._window) / len(self._window)
        return self.estimate

    def reset(self) -> None:
        self._window.clear()
        self.estimate = math.nan


class KalmanEstimator:
    """The paper's scalar Kalman filter (eqs. 8-11), driven by the valve commands.

    In the reaction-force domain the prediction (eq. 8) reads
    ``X_P = X_E - C_f*dt*u_f + C_v*dt*u_v``, with C_f and C_v the model's fill and vent rates in
    lbf/s. Then ``K = (P_E + q) / (P_E + q + r)`` (9), ``P_E = (P_E + q) - K (P_E + q)`` (10),
    ``X_E = X_P + K (Z - X_P)`` (11). A ``None`` sample runs the prediction only.

    Args:
        q: process noise variance, lbf^2 (paper: 0.001).
        r: measurement noise variance, lbf^2 (paper: 4.80 = 2.19^2).
        fill_rate_lbf_per_s: C_f, the force change per second of open fill valve.
        vent_rate_lbf_per_s: C_v, likewise for the vent valve.
        dt_s: sample interval (the LoadCell cycle).
        x0: initial estimate; None takes the first sample.
        p0: initial variance; None takes ``r`` (the first sample is as good as one measurement).

    It is :attr:`converged` once its variance has come down to within
    :data:`CONVERGED_VARIANCE_FACTOR` of :func:`steady_state_variance` (or to ``r`` over
    :data:`MAX_WARMUP_SAMPLES`, for a filter with no steady state).
    """

    def __init__(
        self,
        q: float = PAPER_Q_LBF2,
        r: float = PAPER_R_LBF2,
        fill_rate_lbf_per_s: float = DEFAULT_FILL_RATE_LBF_PER_S,
        vent_rate_lbf_per_s: float = DEFAULT_VENT_RATE_LBF_PER_S,
        dt_s: float = DEFAULT_DT_S,
        *,
        x0: float | None = None,
        p0: float | None = None,
    ):
        checks = (
            ("q", q, q >= 0),
            ("r", r, r > 0),
            ("fill rate", fill_rate_lbf_per_s, fill_rate_lbf_per_s >= 0),
            ("vent rate", vent_rate_lbf_per_s, vent_rate_lbf_per_s >= 0),
            ("dt", dt_s, dt_s > 0),
        )
        for name, value, ok in checks:
            if not ok:  # NaN fails too
                raise ValueError(f"Kalman {name} out of range: {value}")
        self.q = q
        self.r = r
        self.fill_rate_lbf_per_s = fill_rate_lbf_per_s
        self.vent_rate_lbf_per_s = vent_rate_lbf_per_s
        self.dt_s = dt_s
        self._x0 = x0
        self._p0 = p0
        self.converged_variance = max(CONVERGED_VARIANCE_FACTOR * steady_state_variance(q, r),
                                      r / MAX_WARMUP_SAMPLES)
        self.reset()

    def reset(self) -> None:
        self.estimate = math.nan if self._x0 is None else float(self._x0)
        self.variance = self.r if self._p0 is None else float(self._p0)
        self.gain = math.nan

    @property
    def converged(self) -> bool:
        """True once the estimate exists and its variance is near the steady state."""
        return not math.isnan(self.estimate) and self.variance <= self.converged_variance

    def update(self, z_lbf: float | None, fill: bool = False, vent: bool = False) -> float:
        """Predict with the valve command of the interval just ended, then correct with ``z``."""
        if math.isnan(self.estimate):  # not initialised: the first sample is the estimate
            if z_lbf is not None:
                self.estimate = float(z_lbf)
            return self.estimate
        x_p = (
            self.estimate
            - self.fill_rate_lbf_per_s * self.dt_s * (1.0 if fill else 0.0)
            + self.vent_rate_lbf_per_s * self.dt_s * (1.0 if vent else 0.0)
        )  # (8)
        p_p = self.variance + self.q
        if z_lbf is None:
            self.estimate, self.variance = x_p, p_p
            return x_p
        k = p_p / (p_p + self.r)  # (9)
        self.variance = p_p - k * p_p  # (10)
        self.estimate = x_p + k * (z_lbf - x_p)  # (11)
        self.gain = k
        return self.estimate


Estimator = MovingAverageEstimator | KalmanEstimator


def bang_bang(estimate_lbf: float, setpoint_lbf: float, deadband_lbf: float) -> tuple[bool, bool]:
    """The valve command ``(fill, vent)`` for an estimate.

    Outside ``setpoint ± deadband`` the valve that moves the force back opens: above the band
    (too heavy) Fill, below it (too light) Vent. Inside or on the band edge both are closed, and
    so they are for a NaN estimate. Never both.
    """
    if not deadband_lbf >= 0:
        raise ValueError(f"deadband must be >= 0 lbf, got {deadband_lbf}")
    error = estimate_lbf - setpoint_lbf
    if error > deadband_lbf:
        return True, False
    if error < -deadband_lbf:
        return False, True
    return False, False


def valve_command(
    estimator: Estimator, setpoint_lbf: float, deadband_lbf: float
) -> tuple[bool, bool]:
    """:func:`bang_bang` on the estimator's estimate, both valves closed until it has
    :attr:`converged`."""
    if not estimator.converged:
        return False, False
    return bang_bang(estimator.estimate, setpoint_lbf, deadband_lbf)


def make_estimator(
    controller: str,
    *,
    ma_window: int = 20,
    kf_q: float = PAPER_Q_LBF2,
    kf_r: float = PAPER_R_LBF2,
    kf_fill_rate_lbf_per_s: float = DEFAULT_FILL_RATE_LBF_PER_S,
    kf_vent_rate_lbf_per_s: float = DEFAULT_VENT_RATE_LBF_PER_S,
    dt_s: float = DEFAULT_DT_S,
) -> Estimator:
    """``"ma"`` -> :class:`MovingAverageEstimator`, ``"kf"`` -> :class:`KalmanEstimator`."""
    if controller == "ma":
        return MovingAverageEstimator(ma_window)
    if controller == "kf":
        return KalmanEstimator(
            q=kf_q,
            r=kf_r,
            fill_rate_lbf_per_s=kf_fill_rate_lbf_per_s,
            vent_rate_lbf_per_s=kf_vent_rate_lbf_per_s,
            dt_s=dt_s,
        )
    raise ValueError(f"controller must be 'ma' (moving average) or 'kf' (Kalman): {controller!r}")
