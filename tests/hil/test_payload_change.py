"""A payload change: a sample taken aboard (+12 lbf of wet weight at 60 s), a drop weight released
(-8 lbf at 150 s), at a constant 30 lbf setpoint (``fixtures/scenarios/payload-change.toml``).

The controller must bring the reaction force back into the band without lifting off the seabed.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hil.checks import evaluate
from hil.runner.loop import ClosedLoop, LoopOptions
from hil.sensors.loadcell import LoadCell


def test_kalman_restores_the_setpoint_after_each_payload_change(hil_run):
    result = hil_run("payload-change", controller="kf")
    assert result.check("plant.off_bottom_s")
    assert result.check("stability.max_overshoot_lbf")
    assert result.check("stability.min_time_in_band")
    assert result.check("gas.waste_ratio")
    # A payload step is outside the Kalman filter's model, which it trusts (gain ≈ 0.014 a
    # sample, a time constant of about 7 s): it takes longer to settle than after a setpoint
    # step, for which the default 15 s is made. 30 s is this suite's limit for a payload step.
    assert result.check("stability.max_settling_time_s", at_most=30.0)
    record = result.record
    end = record.t_s >= record.t_s[-1] - 30.0
    assert np.all(np.abs(record.force_true_lbf[end] - 30.0) <= 2.5)


@pytest.mark.stub
@pytest.mark.xfail(strict=True, reason=(
    "the stub's Kalman filter meets an unmodelled payload step with a staircase of short fill "
    "pulses (about 20 openings a minute against the limit of 10) and settles in about 17 s "
    "against 15 s; strict, so a controller that fixes it turns this red until the test is updated"))
def test_kalman_meets_the_default_limits_after_a_payload_change(hil_run):
    result = hil_run("payload-change", controller="kf")
    assert result.passed, result.summary()


@pytest.mark.stub
def test_moving_average_overshoots_a_payload_change_and_uses_more_air(hil_run):
    kf = hil_run("payload-change", controller="kf")
    ma = hil_run("payload-change", controller="ma")
    assert not ma.check("stability.max_overshoot_lbf")
    assert ma.check("gas.waste_ratio").extra["used_g"] > 2 * kf.check("gas.waste_ratio").extra[
        "used_g"]


def test_a_heavier_payload_by_hand(hil_scenario, hil_plant, hil_link, hil_options):
    """The same mission driven with the lower-level fixtures: a 20 lbf payload, one step."""
    base = hil_scenario("payload-change", duration_s=120.0)
    scenario = dataclasses.replace(base, disturbances=dataclasses.replace(
        base.disturbances, payload_changes_lbf=((40.0, 20.0),)))
    plant = hil_plant(scenario)
    sensor = LoadCell(plant.profile.loadcell, np.random.default_rng(hil_options.seed))
    link = hil_link("kf", deadband_lbf=scenario.deadband_lbf)
    loop = ClosedLoop(scenario, plant, sensor, link.bus, link.codec,
                      deadband_lbf=scenario.deadband_lbf,
                      options=LoopOptions(fast=hil_options.fast),
                      controller_gone=link.controller.gone)
    record = loop.run().record
    checks = {m.name: m for m in evaluate(record, {"stability.max_settling_time_s": 45.0})}
    assert checks["plant.off_bottom_s"].passed, checks["plant.off_bottom_s"].summary()
    assert checks["stability.max_settling_time_s"].passed, \
        checks["stability.max_settling_time_s"].summary()
    after = record.t_s >= 100.0
    assert np.all(np.abs(record.force_true_lbf[after] - 30.0) <= scenario.deadband_lbf)
