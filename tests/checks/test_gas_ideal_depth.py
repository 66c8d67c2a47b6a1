"""``gas.waste_ratio``'s ideal follows the depth as well as the setpoint (issue 10: holding a
constant setpoint read "55x ... ideal 0.0 g" although the descent needs air)."""

from __future__ import annotations

import numpy as np

from hil.runner.run import RunOptions, run_bench

DESCENT = """
description = "hold the starting 45 lbf while the seabed slopes down from 6.1 to 10.7 m"
plant = "paper"
duration_s = 200.0
deadband_lbf = 2.5
[setpoint]
kind = "steps"
steps = [[0.0, 45.0]]
[disturbances]
depth_profile_m = [[0.0, 6.096], [20.0, 6.096], [120.0, 10.67]]
"""


def test_a_constant_setpoint_over_a_descent_has_the_descents_air_as_its_ideal(tmp_path):
    scenario = tmp_path / "descent.toml"
    scenario.write_text(DESCENT)
    result = run_bench(RunOptions(scenario=scenario, controller="kf"))
    waste = result.check("gas.waste_ratio")
    record = result.loop.record
    # A monotone descent at one setpoint: the ideal is the air the last sample's buoyancy needs
    # beyond the first's (each lbf takes more air deeper down), never vented.
    required = record.wet_weight_lbf - record.setpoint_lbf
    need_kg = required * record.air_per_buoyancy_kg_per_lbf
    expected_g = max(need_kg[-1] - record.initial_buoyancy_lbf
                     * record.air_per_buoyancy_kg_per_lbf[0], 0.0) * 1e3
    assert np.all(np.diff(record.air_per_buoyancy_kg_per_lbf) >= 0)  # it is a descent
    assert expected_g > 1.0
    # (the wet weight moves a little with the depth too: the ideal counts each rise)
    assert abs(waste.extra["ideal_g"] - expected_g) < 0.01 * expected_g
    assert "ideal 0.0 g" not in waste.detail
    assert waste.passed, waste.summary()  # the controller used about what the descent needs


def test_the_paper_step_ideal_is_unchanged():
    """Constant depth: the ideal is the steps' air, as before (the paper's table keeps its
    figures)."""
    result = run_bench(RunOptions(duration_s=120, controller="kf"))
    record = result.loop.record
    required = record.wet_weight_lbf - record.setpoint_lbf
    starts = np.concatenate(([0], np.flatnonzero(np.diff(required) != 0) + 1))
    need = required[starts] * record.air_per_buoyancy_kg_per_lbf[starts]
    previous = np.concatenate(([record.initial_buoyancy_lbf
                                * record.air_per_buoyancy_kg_per_lbf[0]], need[:-1]))
    steps_ideal_g = float(np.sum(np.maximum(need - previous, 0.0))) * 1e3
    assert abs(result.check("gas.waste_ratio").extra["ideal_g"] - steps_ideal_g) < 1e-6
