"""The paper's open-loop stimuli and the one analysis its Figs. 5-8 rest on: an estimate's lag.

Pure functions over numpy arrays and ``can.Message`` lists: no bus, no clock.
"""

from __future__ import annotations

import math

import can
import numpy as np

from hil.protocol import Codec, LoadCell, Setpoint, SetpointMode

SAMPLE_PERIOD_S = 0.1  # the DBC's LoadCell cycle
PAPER_SIGMA_LBF = 2.19  # Fig. 2
MA_DELAY_S = (20 - 1) / 2 * SAMPLE_PERIOD_S  # eq. 1: 0.95 s for N = 20 at 10 Hz


def square_wave(
    t_s: np.ndarray, *, low_lbf: float = 15.0, high_lbf: float = 45.0, period_s: float = 105.0,
    rate_lbf_per_s: float = 6.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's square-wave setpoint (starting high) and a true force that follows each
    step at the valves' rate, as the ballast chamber does: ``(setpoint, truth)``.

    The force starts to move one sample after the step, as a real chamber does: the valve
    opens on the controller's answer to the first sample that sees the new setpoint.
    """
    half = period_s / 2
    setpoint = np.where(np.floor(t_s / half + 1e-9) % 2 == 0, high_lbf, low_lbf)
    truth = np.empty_like(t_s)
    x = truth[0] = setpoint[0]
    for i in range(1, t_s.size):
        target, step = setpoint[i - 1], rate_lbf_per_s * (t_s[i] - t_s[i - 1])
        x = min(x + step, target) if target > x else max(x - step, target)
        truth[i] = x
    return setpoint, truth


def edges(t_s: np.ndarray, setpoint: np.ndarray) -> np.ndarray:
    """Times at which the setpoint steps."""
    return t_s[1:][np.diff(setpoint) != 0]


def bench_frames(
    codec: Codec, t_s: np.ndarray, force_lbf: np.ndarray, setpoint_lbf: np.ndarray,
    deadband_lbf: float, *, setpoint_period_s: float = 1.0,
) -> list[can.Message]:
    """The frames a bench sends for these samples: a LoadCell per sample, and a Setpoint at
    the start, on every change and at least every ``setpoint_period_s`` (as the DBC says)."""
    out: list[can.Message] = []
    last_sent, last_value, sp_counter = -math.inf, None, 0
    for k, (t, force, sp) in enumerate(zip(t_s, force_lbf, setpoint_lbf, strict=True)):
        if sp != last_value or t - last_sent >= setpoint_period_s - 1e-9:
            msg = codec.encode(Setpoint(float(sp), deadband_lbf, SetpointMode.REGULATE,
                                        sp_counter & 0xFF))
            msg.timestamp = float(t)
            out.append(msg)
            last_sent, last_value, sp_counter = t, sp, sp_counter + 1
        msg = codec.encode(LoadCell(round(float(force), 2), k & 0xFF))
        msg.timestamp = float(t)
        out.append(msg)
    return out


def lag_s(
    t_s: np.ndarray, reference: np.ndarray, estimate: np.ndarray,
    windows: list[tuple[float, float]], *, search_s: tuple[float, float] = (-1.0, 3.0),
    step_s: float = 0.01,
) -> float:
    """The delay τ that best explains ``estimate(t) ≈ reference(t − τ)`` inside ``windows``
    (least squares over a grid of τ): 0.95 s for the paper's moving average on a ramp."""
    mask = np.zeros(t_s.size, dtype=bool)
    for start, stop in windows:
        mask |= (t_s >= start) & (t_s < stop)
    mask &= ~np.isnan(estimate)
    taus = np.arange(search_s[0], search_s[1] + step_s / 2, step_s)
    cost = [np.mean((estimate[mask] - np.interp(t_s[mask] - tau, t_s, reference)) ** 2)
            for tau in taus]
    return float(taus[int(np.argmin(cost))])


def centred_average(x: np.ndarray, n: int = 21) -> np.ndarray:
    """A zero-phase moving average (``n`` odd): the reference for a recorded log's true force,
    which no log holds. Edges are averaged over what is there."""
    kernel = np.ones(n)
    num = np.convolve(x, kernel, mode="same")
    den = np.convolve(np.ones_like(x), kernel, mode="same")
    return num / den
