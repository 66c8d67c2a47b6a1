"""The checks on hand-made records: each one fails where it should, and only there."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.checks import Outcome, Verdict, evaluate, resolve_limits, verdict
from hil.checks.builder import RecordBuilder
from hil.errors import ConfigError
from hil.trace import TraceRow

T = 0.1


def record(force, setpoint=30.0, deadband=2.0, *, events=(), latency=1e-3, schedule=0.0,
           clock="fast", heartbeat_every=10, used_kg=0.0, estimate=None):
    force = np.asarray(force, dtype=float)
    n = force.size
    sp = np.broadcast_to(np.asarray(setpoint, dtype=float), (n,))
    builder = RecordBuilder(clock, T, 2.0, 30.0)
    for k in range(n):
        est = force[k] if estimate is None else estimate[k]
        builder.add_row(TraceRow(
            t_s=k * T, setpoint_lbf=sp[k], deadband_lbf=deadband, force_true_lbf=force[k],
            force_measured_lbf=force[k], estimate_lbf=est, fill=False, vent=False,
            off_bottom=force[k] <= 0, wet_weight_lbf=60.0,
            cylinder_air_kg=2.0 - used_kg * k / n, air_per_buoyancy_kg_per_lbf=0.000855,
            latency_s=latency[k] if np.ndim(latency) else latency,
            schedule_error_s=schedule[k] if np.ndim(schedule) else schedule))
    builder.valve_events.extend(events)
    builder.heartbeats.extend(k * T for k in range(0, n, heartbeat_every))
    builder.final_cylinder_air_kg = 2.0 - used_kg
    return builder.build(n * T)


def by_name(measurements):
    return {m.name: m for m in measurements}


def test_a_quiet_hold_passes_everything():
    # Out of the band for its first second (so the hold judges the controller), then quiet.
    m = by_name(evaluate(record(np.r_[np.full(10, 33.0), np.full(590, 30.5)])))
    assert all(x.outcome is not Outcome.FAIL for x in m.values()), [
        x.summary() for x in m.values() if x.outcome is Outcome.FAIL]
    assert verdict(list(m.values())) is Verdict.PASS


def test_overshoot_settling_and_time_in_band_of_a_step():
    # Setpoint steps from 45 to 15 at sample 100; the force ramps down 0.6 lbf per sample and
    # undershoots to 11 (2 lbf beyond the 13..17 band), then returns to 15.
    force = np.concatenate([np.full(100, 45.0), np.linspace(45, 11, 57), np.linspace(11, 15, 20),
                            np.full(423, 15.0)])
    sp = np.concatenate([np.full(100, 45.0), np.full(500, 15.0)])
    m = by_name(evaluate(record(force, sp, 2.0)))
    assert m["stability.max_overshoot_lbf"].value == pytest.approx(2.0, abs=0.01)
    assert m["stability.max_overshoot_lbf"].outcome is Outcome.FAIL
    assert m["stability.max_overshoot_lbf"].at_s == pytest.approx(15.6, abs=0.05)
    # Inside to stay once back above 13: 5 + 5.1 s after the step.
    settle = m["stability.max_settling_time_s"].value
    assert 6.0 < settle < 7.5
    assert m["stability.min_time_in_band"].value < 1.0


def test_limit_cycle_is_found_with_its_frequency():
    t = np.arange(1200) * T
    force = 30 + 4.4 * np.sin(2 * np.pi * 0.24 * t)
    m = by_name(evaluate(record(force)))
    cycle = m["stability.limit_cycle_segments"]
    assert cycle.outcome is Outcome.FAIL and cycle.value == 1
    assert cycle.extra["peak_hz"][0] == pytest.approx(0.24, abs=0.01)
    assert m["stability.rms_error_lbf"].value == pytest.approx(4.4 / math.sqrt(2), rel=0.02)


def test_noise_inside_the_band_is_no_limit_cycle():
    rng = np.random.default_rng(0)
    force = 30 + rng.uniform(-1.5, 1.5, 1200)
    assert by_name(evaluate(record(force)))["stability.limit_cycle_segments"].value == 0


def test_valve_checks_on_command_events():
    events = [(0.0, False, False)]
    for i in range(12):  # 12 fill openings of 0.2 s within the first minute
        events += [(1.0 + 4 * i, True, False), (1.2 + 4 * i, False, False)]
    events += [(70.0, True, True), (70.03, False, False)]  # an interlock violation, 30 ms
    m = by_name(evaluate(record(np.full(1200, 30.0), events=events)))
    assert m["valves.max_opens_per_min"].value == 12
    assert m["valves.max_opens_per_min"].outcome is Outcome.FAIL
    assert m["valves.interlock_violations"].value == 1
    assert m["valves.interlock_violations"].at_s == pytest.approx(70.0)
    assert m["valves.min_on_time_s"].value == pytest.approx(0.03)
    assert m["valves.min_on_time_s"].outcome is Outcome.FAIL
    assert m["valves.duty_cycle"].value == pytest.approx((12 * 0.2 + 0.03) / 120, rel=1e-6)


def test_gas_waste_against_the_ideal():
    # A step from 45 to 15 lbf needs 30 lbf of buoyancy: 30 × 0.855 g = 25.7 g of air.
    sp = np.concatenate([np.full(100, 45.0), np.full(500, 15.0)])
    m = by_name(evaluate(record(np.where(sp > 20, 45.0, 15.0), sp, used_kg=0.0770)))
    assert m["gas.waste_ratio"].extra["ideal_g"] == pytest.approx(25.65, abs=0.01)
    assert m["gas.waste_ratio"].value == pytest.approx(3.0, abs=0.01)
    assert m["gas.waste_ratio"].outcome is Outcome.FAIL


def test_timing_checks_and_the_bench_self_check():
    latency = np.full(300, 2e-3)
    latency[[10, 20]] = np.nan
    m = by_name(evaluate(record(np.full(300, 30.0), latency=latency, heartbeat_every=30)))
    assert m["timing.missed_replies"].value == 2
    assert m["timing.missed_replies"].at_s == pytest.approx(1.0)
    assert m["timing.heartbeat_period_max_s"].value == pytest.approx(3.0)
    assert m["timing.heartbeat_period_max_s"].outcome is Outcome.FAIL
    assert m["timing.response_latency_p99_ms"].value == pytest.approx(2.0)


def test_a_late_bench_is_inconclusive_never_fail():
    schedule = np.full(300, 5e-3)  # 5 ms late on every frame
    latency = np.full(300, 0.2)  # and the controller is slow too
    measurements = evaluate(record(np.full(300, 30.0), latency=latency, schedule=schedule,
                                   clock="realtime"))
    m = by_name(measurements)
    assert m["timing.bench_schedule_error_p99_us"].outcome is Outcome.FAIL
    assert m["timing.response_latency_p99_ms"].outcome is Outcome.FAIL
    assert verdict(measurements) is Verdict.INCONCLUSIVE
    assert verdict(measurements, aborted=True) is Verdict.ABORTED


def test_stability_is_judged_on_the_true_force_and_reported_on_the_estimate():
    true = np.full(600, 36.0)  # 6 lbf off: out of band, all along
    estimate = np.full(600, 30.0)  # the controller believes it is on target
    m = by_name(evaluate(record(true, estimate=estimate)))
    assert m["stability.rms_error_lbf"].outcome is Outcome.FAIL
    assert m["estimate.rms_error_lbf"].outcome is Outcome.INFO
    assert m["estimate.rms_error_lbf"].value == pytest.approx(0.0)


def test_limit_overrides_keep_their_direction_and_refuse_unknown_names():
    limits = resolve_limits(
        {"valves.max_opens_per_min": 20, "gas.cylinder_remaining_fraction": 0.5})
    assert str(limits["valves.max_opens_per_min"]) == "<= 20"
    assert str(limits["gas.cylinder_remaining_fraction"]) == ">= 0.5"
    with pytest.raises(ConfigError, match=r"no check named 'valves\.max_open'"):
        resolve_limits({"valves.max_open": 3})
    with pytest.raises(ConfigError, match="expected a number"):
        resolve_limits({"valves.max_opens_per_min": "many"})
