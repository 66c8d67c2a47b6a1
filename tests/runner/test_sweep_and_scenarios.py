"""The paper's table from ``hil sweep``, and the shipped scenarios."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from hil.checks import Verdict
from hil.errors import ConfigError
from hil.runner.run import RunOptions, run_bench
from hil.scenarios import known_scenarios, load_scenario


def test_sweep_reproduces_the_papers_table(tmp_path):
    out = tmp_path / "sweep.json"
    done = subprocess.run(
        [sys.executable, "-m", "hil", "sweep", "--controller", "ma,kf", "--deadband",
         "7,5,1.25", "--seeds", "1", "--fast", "--json", str(out)],
        capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    rows = {(r["controller"], r["deadband_lbf"]): r for r in json.loads(out.read_text())["rows"]}
    assert rows[("ma", 7.0)]["holds"] and rows[("ma", 5.0)]["holds"]
    assert not rows[("ma", 1.25)]["holds"]
    assert rows[("ma", 1.25)]["limit_cycling_runs"] == 1
    assert all(rows[("kf", d)]["holds"] for d in (7.0, 5.0, 1.25))
    assert all(r["agrees_with_paper"] for r in rows.values())
    # The moving average at ±1.25 burns several times the ideal air and cycles its valves.
    assert rows[("ma", 1.25)]["median_gas.waste_ratio"] > 4
    assert rows[("ma", 1.25)]["median_openings"] > 5 * rows[("kf", 1.25)]["median_openings"]
    assert "holds 1/1" in done.stdout and "fails 1/1" in done.stdout


def test_every_shipped_scenario_loads():
    names = known_scenarios()
    assert {"paper-step", "payload-change", "seafloor", "long-mission"} <= set(names)
    for name in names:
        assert load_scenario(name).duration_s > 0


def test_payload_change_exposes_the_kalman_filters_trust_in_its_model():
    # q = 0.001 makes the paper's filter trust its valve model: a sudden 12 lbf payload is an
    # un-modelled disturbance it follows with a ~7 s time constant, hunting as it goes. The
    # moving average at a band it can hold (±5) just follows the measurement.
    kf = run_bench(RunOptions(scenario="payload-change", controller="kf", seed=1,
                              deadband_lbf=5.0))
    ma = run_bench(RunOptions(scenario="payload-change", controller="ma", seed=1,
                              deadband_lbf=5.0))
    assert ma.verdict is Verdict.PASS, ma.summary()
    settle = kf.check("stability.max_settling_time_s")
    assert settle.value > 15.0 and settle.at_s == pytest.approx(60.0)
    assert kf.loop.record.wet_weight_lbf.max() == pytest.approx(72.0)


def test_seafloor_depth_changes_move_the_true_force_the_estimate_misses():
    result = run_bench(RunOptions(scenario="seafloor", controller="kf", seed=1))
    record = result.loop.record
    # Boyle's law: descending squeezes the chamber, the vehicle gets heavier on the seabed.
    descent = slice(310, 890)  # 31 s to 89 s: 6.1 m down to 10.7 m
    closed = ~record.fill[descent] & ~record.vent[descent]
    # Intervals with both valves closed at their start and through the 10 ms reply latency.
    rise = np.diff(record.force_true_lbf[descent])[1:][closed[1:-1] & closed[:-2]]
    assert rise.size > 100 and (rise > 0).all()
    gap = abs(record.estimate_lbf - record.force_true_lbf)[100:]
    assert gap.max() > 2.0
    # Judged on the true force, the hold is worse than the controller's own estimate says.
    assert (result.check("stability.min_time_in_band").value
            < result.check("estimate.min_time_in_band").value)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("duration_s = -5\n", "duration_s: got -5.0, expected a number > 0"),
        ("[setpoint]\nkind = 'sine'\n", "setpoint.kind: got 'sine', expected one of"),
        ("[setpoint]\nlow_lbf = 50\nhigh_lbf = 10\n", "setpoint.low_lbf: low_lbf = 50 must be"),
        ("[limits]\n'valves.max_open' = 3\n", "limits.valves.max_open: no check named"),
        ("[disturbances]\ndepth_profile_m = [[10, 5], [5, 6]]\n",
         "disturbances.depth_profile_m[1]: time 5 s does not come after 10 s"),
        ("colour = 'red'\n", "colour: unknown key; allowed here:"),
    ],
)
def test_bad_scenarios_name_the_file_and_field(tmp_path, text, message):
    path = tmp_path / "mine.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as caught:
        load_scenario(path)
    assert str(caught.value).startswith(f"{path}: ")
    assert message in str(caught.value)


def test_scenario_limits_override_the_defaults(tmp_path):
    path = tmp_path / "lenient.toml"
    path.write_text("duration_s = 60\ndeadband_lbf = 1.25\n[limits]\n"
                    "'valves.max_opens_per_min' = 1000\n'stability.limit_cycle_segments' = 99\n"
                    "'stability.max_overshoot_lbf' = 99\n'stability.max_settling_time_s' = 999\n"
                    "'stability.min_time_in_band' = 0\n'stability.rms_error_lbf' = 99\n"
                    "'gas.waste_ratio' = 99\n")
    result = run_bench(RunOptions(scenario=path, controller="ma"))
    assert str(result.check("valves.max_opens_per_min").limit) == "<= 1000"
    assert result.verdict is Verdict.PASS, result.summary()
