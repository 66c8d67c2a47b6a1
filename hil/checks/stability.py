"""Stability of the regulated force: overshoot, settling, time in band, RMS error, limit cycles.

A run is cut into *holds*: stretches of constant setpoint and deadband, also cut where the payload
changes (a disturbance the controller must answer). Each hold is judged on its own; the run's
figure is the worst hold. The functions take any force series, so the bench judges the true plant
force and reports the controller's estimate with the same code.

Settling allows for what the load cell can resolve. A controller knows the force only through its
sensor, so it cannot put the true force closer to a band edge than the sensor's error averaged
over the time it has to settle; a bang-bang controller stops at the edge by its estimate, and so
often comes to rest just outside the band. A hold has settled once the
force stays within the band widened by :func:`resolvable_error_lbf`: twice the standard error of
the run's own sensor error (measured − true, which only a bench knows) averaged over
:data:`RESOLUTION_WINDOW_S`. A noise-free sensor gets no allowance, nor does the controller's own
estimate (it acts on exactly that). Overshoot, time in band and limit cycles are judged on the
band itself.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from hil.checks.record import RunRecord

#: Band of the spectral search for a limit cycle (the notes: 0.05–0.5 Hz).
LIMIT_CYCLE_BAND_HZ = (0.05, 0.5)
#: The averaging time of the settling allowance: the default settling limit, the time a
#: controller has to find the band.
RESOLUTION_WINDOW_S = 15.0
#: Coverage factor of the allowance (k = 2, about 95 % for a normal error, as in the GUM's
#: expanded uncertainty).
RESOLUTION_COVERAGE = 2.0
#: How far apart two sensor errors may be and still count as correlated, for the allowance.
RESOLUTION_MAX_LAG_S = 3.0


@dataclass(frozen=True)
class Hold:
    """One hold: samples ``[start, stop)`` at a constant setpoint and band."""

    start: int
    stop: int
    setpoint_lbf: float
    deadband_lbf: float


@dataclass(frozen=True)
class HoldStats:
    """What one hold did."""

    hold: Hold
    entered_at: int | None  # first sample inside the band
    settled_at: int | None  # first sample after which the force stays within the band ± the
    # settling tolerance until the end
    overshoot_lbf: float  # beyond the band on the far side, after entering it
    overshoot_at: int | None
    time_in_band: float  # fraction of samples after entry that are inside
    alternating_exits: int  # band exits whose side differs from the previous exit's
    reversals: int  # fill→vent or vent→fill changes of the valve that acts
    peak_hz: float  # dominant frequency of the error after entry, within the band
    limit_cycle: bool
    settle_tolerance_lbf: float = 0.0  # how far beyond the band still counts as settled


def resolvable_error_lbf(record: RunRecord) -> float:
    """What the run's load cell can resolve within :data:`RESOLUTION_WINDOW_S`, in lbf.

    :data:`RESOLUTION_COVERAGE` times the standard error of the sensor error
    (``force_measured - force_true``) averaged over that window: the error of the best estimate
    a controller could make from the sensor in that time, the noise's colour included (the
    paper's AR(1) load cell gives about 0.73 lbf; white noise of the same sigma 0.36 lbf). The
    variance of that mean is the error's long-run variance over the window's samples, estimated
    with Bartlett weights out to :data:`RESOLUTION_MAX_LAG_S` (the paper's noise is correlated
    over a few samples; a slower drift would be under-counted, which only makes the allowance
    smaller). A constant offset is not counted: that is an error, not noise. 0 for a noise-free
    sensor, or a run of fewer than two windows (too little to tell, so no allowance).
    """
    error = record.force_measured_lbf - record.force_true_lbf
    # A faulty sensor's error is the fault, not what the load cell resolves: counting it would
    # widen the settling band by the fault and pass what should fail.
    error = error[np.isfinite(error) & ~sensor_faulted(record)]
    window = max(1, round(RESOLUTION_WINDOW_S / record.sample_period_s))
    if error.size < 2 * window:
        return 0.0
    error = error - error.mean()
    lags = min(round(RESOLUTION_MAX_LAG_S / record.sample_period_s), error.size - 1)
    n = error.size
    long_run = float(error @ error) / n
    for k in range(1, lags + 1):
        long_run += 2.0 * (1.0 - k / (lags + 1)) * float(error[k:] @ error[:-k]) / n
    return RESOLUTION_COVERAGE * math.sqrt(max(long_run, 0.0) / window)


def sensor_faulted(record: RunRecord) -> np.ndarray:
    """Per sample: a ``sensor.*`` fault was active, or the frame said its reading was bad."""
    mask = record.sensor_fault | record.reading_invalid
    for window in record.faults:
        if window.kind.startswith("sensor."):
            end = np.inf if window.end_s is None else window.end_s
            mask = mask | ((record.t_s >= window.start_s) & (record.t_s < end))
    return mask


def holds(record: RunRecord) -> list[Hold]:
    """Cut the run at every change of setpoint, deadband or wet weight."""
    n = record.samples
    if n == 0:
        return []
    change = (
        (np.diff(record.setpoint_lbf) != 0)
        | (np.diff(record.deadband_lbf) != 0)
        | (np.abs(np.diff(record.wet_weight_lbf)) > 1e-9)
    )
    edges = [0, *(np.flatnonzero(change) + 1).tolist(), n]
    return [
        Hold(a, b, float(record.setpoint_lbf[a]), float(record.deadband_lbf[a]))
        for a, b in itertools.pairwise(edges)
        if b > a
    ]


def hold_stats(
    hold: Hold,
    force_lbf: np.ndarray,
    fill: np.ndarray,
    vent: np.ndarray,
    period_s: float,
    *,
    settle_tolerance_lbf: float = 0.0,
) -> HoldStats:
    """Judge one hold of ``force_lbf`` (true force or estimate); settled means within the band
    widened by ``settle_tolerance_lbf`` on both sides, to stay."""
    if not settle_tolerance_lbf >= 0:
        raise ValueError(f"settling tolerance must be >= 0 lbf, got {settle_tolerance_lbf}")
    x = force_lbf[hold.start : hold.stop]
    lo, hi = hold.setpoint_lbf - hold.deadband_lbf, hold.setpoint_lbf + hold.deadband_lbf
    valid = ~np.isnan(x)
    inside = (x >= lo) & (x <= hi) & valid
    entered = int(np.argmax(inside)) if inside.any() else None
    near = (x >= lo - settle_tolerance_lbf) & (x <= hi + settle_tolerance_lbf) & valid
    settled = None
    if near.size and near[-1]:
        outside = np.flatnonzero(~near)
        settled = int(outside[-1]) + 1 if outside.size else 0
    overshoot, overshoot_at = 0.0, None
    time_in_band = 0.0
    alternating = reversals = 0
    peak_hz = math.nan
    if entered is not None:
        after = x[entered:]
        above = np.nan_to_num(after - hi, nan=0.0)
        below = np.nan_to_num(lo - after, nan=0.0)
        start_force = x[0] if valid[0] else hold.setpoint_lbf
        # Coming down into the band, overshoot is below it; coming up, above it. A hold that
        # starts in the band may overshoot either way.
        if start_force > hi:
            beyond = below
        elif start_force < lo:
            beyond = above
        else:
            beyond = np.maximum(above, below)
        if beyond.size and beyond.max() > 0:
            overshoot = float(beyond.max())
            overshoot_at = hold.start + entered + int(beyond.argmax())
        time_in_band = float(inside[entered:].mean())
        side = np.where(after > hi, 1, np.where(after < lo, -1, 0))
        exits = side[1:][(side[1:] != 0) & (side[:-1] == 0)]
        alternating = int(np.count_nonzero(np.diff(exits))) if exits.size > 1 else 0
        acting = np.where(fill[hold.start + entered : hold.stop], 1,
                          np.where(vent[hold.start + entered : hold.stop], -1, 0))
        acting = acting[acting != 0]
        reversals = int(np.count_nonzero(np.diff(acting))) if acting.size > 1 else 0
        peak_hz = _peak_frequency_hz(after[~np.isnan(after)] - hold.setpoint_lbf, period_s)
    minutes = max((hold.stop - hold.start) * period_s / 60.0, 1e-9)
    limit_cycle = alternating >= 2 or (alternating >= 1 and reversals / minutes >= 2.0)
    return HoldStats(
        hold=hold,
        entered_at=None if entered is None else hold.start + entered,
        settled_at=None if settled is None else hold.start + settled,
        overshoot_lbf=overshoot,
        overshoot_at=overshoot_at,
        time_in_band=time_in_band,
        alternating_exits=alternating,
        reversals=reversals,
        peak_hz=peak_hz,
        limit_cycle=limit_cycle,
        settle_tolerance_lbf=settle_tolerance_lbf,
    )


def _peak_frequency_hz(error: np.ndarray, period_s: float) -> float:
    """The strongest frequency of ``error`` inside the limit-cycle band, NaN if too short."""
    if error.size < 64:
        return math.nan
    spectrum = np.abs(np.fft.rfft(error - error.mean()))
    freqs = np.fft.rfftfreq(error.size, period_s)
    band = (freqs >= LIMIT_CYCLE_BAND_HZ[0]) & (freqs <= LIMIT_CYCLE_BAND_HZ[1])
    if not band.any():
        return math.nan
    return float(freqs[band][np.argmax(spectrum[band])])


def all_hold_stats(
    record: RunRecord, force_lbf: np.ndarray, *, settle_tolerance_lbf: float | None = None
) -> list[HoldStats]:
    """:func:`hold_stats` for every hold of the run.

    ``settle_tolerance_lbf`` None: the run's :func:`resolvable_error_lbf` when ``force_lbf`` is
    the record's true force (the bench judging it through the controller's sensor), 0 for any
    other series (the controller's own estimate is what it acts on: nothing to resolve).
    """
    if settle_tolerance_lbf is None:
        settle_tolerance_lbf = (
            resolvable_error_lbf(record) if force_lbf is record.force_true_lbf else 0.0
        )
    return [
        hold_stats(h, force_lbf, record.fill, record.vent, record.sample_period_s,
                   settle_tolerance_lbf=settle_tolerance_lbf)
        for h in holds(record)
    ]


def rms_error_lbf(record: RunRecord, force_lbf: np.ndarray, stats: list[HoldStats]) -> float:
    """RMS of force − setpoint over every hold after the force first entered the band."""
    parts = [
        force_lbf[s.entered_at : s.hold.stop] - s.hold.setpoint_lbf
        for s in stats
        if s.entered_at is not None
    ]
    if not parts:
        return math.nan
    error = np.concatenate(parts)
    error = error[~np.isnan(error)]
    return float(np.sqrt(np.mean(error**2))) if error.size else math.nan
