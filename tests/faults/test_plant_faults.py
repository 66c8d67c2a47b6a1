"""Plant faults: the valves really jam, leak and lag, the supply really fails, and the report
names the fault where no controller could help (issue 9)."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from hil.checks import Outcome, Verdict
from hil.faults import FaultSchedule, parse_fault
from hil.faults.plant import FaultyPlant, effective_valves
from hil.plant.model import PlantModel
from hil.plant.profile import load_plant_profile
from hil.runner.run import RunOptions, run_bench

START, END = 20.0, 40.0


def run(*specs: str, duration_s: float = 60.0, **kw):
    return run_bench(RunOptions(controller="kf", deadband_lbf=2.5, duration_s=duration_s,
                                seed=2, faults=FaultSchedule(tuple(map(parse_fault, specs))),
                                **kw))


def window(record, start=START, end=END):
    return (record.t_s >= start) & (record.t_s < end)


@pytest.fixture(scope="module")
def model():
    return PlantModel(load_plant_profile("paper"))


# -- the pure parts ------------------------------------------------------------------------


def test_a_fraction_of_flow_for_dt_is_full_flow_for_fraction_dt(model):
    state = model.initial_state()
    for fill, vent in ((0.25, 0.0), (0.0, 0.4), (3.0, 0.0)):
        part = model.step(state, fill, vent, 2.0)
        full = model.step(state, bool(fill), bool(vent), 2.0 * (fill or vent))
        assert part.chamber_air_kg == pytest.approx(full.chamber_air_kg, rel=1e-9)
        assert part.t_s == 2.0


def test_a_healthy_plant_does_what_it_is_told(model):
    assert model.effective_valves(1.0, True, False) == (1.0, 0.0)
    assert model.effective_valves(1.0, False, True) == (0.0, 1.0)


@pytest.mark.parametrize(("spec", "fill", "vent", "expected"), [
    ("valve.fill_stuck_open@0", False, False, (1.0, 0.0)),
    ("valve.fill_stuck_closed@0", True, False, (0.0, 0.0)),
    ("valve.vent_stuck_open@0", False, False, (0.0, 1.0)),
    ("valve.vent_stuck_closed@0", False, True, (0.0, 0.0)),
    ("valve.fill_leak@0:fraction=0.1", False, False, (0.1, 0.0)),
    ("valve.fill_leak@0:fraction=0.1", True, False, (1.0, 0.0)),
    ("valve.vent_leak@0:fraction=0.2", False, False, (0.0, 0.2)),
    ("supply.empty@0", True, False, (0.0, 0.0)),
    ("supply.regulator_fail@0:flow_factor=3", True, False, (3.0, 0.0)),
    ("chamber.leak@0:fraction=0.05", False, True, (0.0, 1.05)),
    ("chamber.leak@0:fraction=0.05", False, False, (0.0, 0.05)),
])
def test_effective_valves(spec, fill, vent, expected):
    assert effective_valves((parse_fault(spec),), 5.0, fill, vent) == pytest.approx(expected)


def test_effective_valves_outside_the_window_are_the_command():
    w = (parse_fault("valve.fill_stuck_open@10+5"),)
    assert effective_valves(w, 9.99, False, False) == (0.0, 0.0)
    assert effective_valves(w, 10.0, False, False) == (1.0, 0.0)
    assert effective_valves(w, 15.0, False, False) == (0.0, 0.0)


def test_a_slow_valve_follows_late():
    w = (parse_fault("valve.slow@0:open_delay_s=0.5,close_delay_s=1"),)
    assert effective_valves(w, 10.4, True, False, fill_since_s=10.0) == (0.0, 0.0)
    assert effective_valves(w, 10.5, True, False, fill_since_s=10.0) == (1.0, 0.0)
    assert effective_valves(w, 10.9, False, False, fill_since_s=10.0) == (1.0, 0.0)
    assert effective_valves(w, 11.0, False, False, fill_since_s=10.0) == (0.0, 0.0)


def test_a_faulty_plant_splits_its_step_where_the_window_begins(model):
    faulty = FaultyPlant(model, FaultSchedule((parse_fault("valve.fill_stuck_open@1+1"),)))
    state = faulty.initial_state()
    stepped = faulty.step(state, False, False, 3.0)
    # One second of full fill flow, nothing before or after it.
    expected = model.step(state, True, False, 1.0)
    assert stepped.chamber_air_kg == pytest.approx(expected.chamber_air_kg, rel=1e-9)
    assert stepped.t_s == 3.0


# -- in a run --------------------------------------------------------------------------------


def test_a_fill_valve_stuck_open_is_in_the_record_and_named_in_the_report(tmp_path):
    result = run(f"valve.fill_stuck_open@{START}+20", out_dir=tmp_path)
    rec = result.loop.record
    w = window(rec)
    assert np.all(rec.fill_effective[w] == 1.0)
    # The controller closed it (and vented against it); the valve passed full flow anyway.
    assert (~rec.fill[w]).sum() > 0.9 * w.sum()
    assert np.all(rec.fill_effective[~w] == rec.fill[~w])
    air = rec.cylinder_air_kg
    assert air[w][-1] < air[w][0]
    assert result.verdict is Verdict.FAIL
    failed = [m for m in result.failures() if "valve.fill_stuck_open@20+20" in m.detail]
    assert failed, result.summary()
    assert all(m.extra["faults"] == ["valve.fill_stuck_open@20+20"] for m in failed)
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["faults"] == [{"kind": "valve.fill_stuck_open", "start_s": 20.0,
                                 "end_s": 40.0, "params": {},
                                 "spec": "valve.fill_stuck_open@20+20"}]
    with open(tmp_path / "trace.csv") as f:
        rows = list(csv.DictReader(f))
    named = {r["t_s"]: r["faults"] for r in rows}
    assert named["20.0"] == "valve.fill_stuck_open" and named["19.900000000000002"] == ""
    assert result.check("faults.max_error_during_fault_lbf").outcome is Outcome.FAIL


def test_a_fill_valve_stuck_closed_starves_the_controller():
    # Over the step to 15 lbf at 52.5 s, and longer than settling allows (15 s).
    result = run("valve.fill_stuck_closed@45+25", duration_s=90.0)
    rec = result.loop.record
    w = window(rec, 45.0, 70.0)
    assert rec.fill[w].any() and np.all(rec.fill_effective[w] == 0.0)
    opened = w & rec.fill
    assert np.ptp(rec.cylinder_air_kg[opened]) == 0.0  # not a gram left the cylinder
    m = result.check("faults.max_error_during_fault_lbf")
    assert m.outcome is Outcome.FAIL and "valve.fill_stuck_closed" in m.detail


# A vent stuck closed matters when the vent is needed: over the step up at 105 s.
@pytest.mark.parametrize(("spec", "duration_s"), [("valve.vent_stuck_open@20+20", 60.0),
                                                  ("valve.vent_stuck_closed@100+20", 130.0)])
def test_a_jammed_vent_is_in_the_record_and_fails_the_run(spec, duration_s):
    result = run(spec, duration_s=duration_s)
    rec = result.loop.record
    w = parse_fault(spec)
    mask = window(rec, w.start_s, w.end_s)
    assert np.all(rec.vent_effective[mask] == (1.0 if "open" in spec else 0.0))
    assert result.verdict is Verdict.FAIL
    assert any(spec in m.detail for m in result.failures()), result.summary()


@pytest.mark.parametrize("kind", ["valve.fill_leak", "valve.vent_leak"])
def test_a_leaking_valve_passes_its_fraction_while_closed(kind):
    result = run(f"{kind}@{START}+20:fraction=0.05")
    rec = result.loop.record
    w = window(rec)
    commanded = rec.fill if kind == "valve.fill_leak" else rec.vent
    effective = rec.fill_effective if kind == "valve.fill_leak" else rec.vent_effective
    assert np.all(effective[w & ~commanded] == 0.05)
    assert np.all(effective[w & commanded] == 1.0)
    if kind == "valve.fill_leak":
        closed = w & ~rec.fill
        assert rec.cylinder_air_kg[closed][-1] < rec.cylinder_air_kg[closed][0]


def test_a_slow_valve_lags_its_command_in_the_trace():
    result = run("valve.slow@0:open_delay_s=0.5,close_delay_s=0.5", duration_s=75.0)
    rec = result.loop.record
    opened = np.flatnonzero(rec.fill[1:] & ~rec.fill[:-1]) + 1
    assert opened.size
    k = int(opened[0])
    # The command took effect 10 ms after sample k; the valve opens 0.5 s after that, between
    # samples k + 5 and k + 6.
    assert np.all(rec.fill_effective[k:k + 6] == 0.0)
    assert rec.fill[k + 6] and rec.fill_effective[k + 6] == 1.0


def test_an_empty_supply_gives_no_air():
    result = run("supply.empty@45+25", duration_s=90.0)
    rec = result.loop.record
    w = window(rec, 45.0, 70.0)
    assert rec.fill[w].any() and np.all(rec.fill_effective[w] == 0.0)
    assert np.ptp(rec.cylinder_air_kg[w]) == 0.0
    m = result.check("faults.max_error_during_fault_lbf")
    assert m.outcome is Outcome.FAIL and m.at_s >= 52.5 + 15.0


def test_a_short_starvation_inside_the_settling_allowance_is_caught_by_recovery():
    """45-60 s ends before settling from the 52.5 s step is due: the error during it is the
    allowed approach, but the force is late into the band after it."""
    result = run("supply.empty@45+15", duration_s=90.0)
    assert result.check("faults.max_error_during_fault_lbf").outcome is Outcome.PASS
    m = result.check("faults.recovery_s")
    assert m.outcome is Outcome.FAIL and "supply.empty@45+15" in m.detail


def test_a_failed_regulator_fills_three_times_as_fast():
    healthy = run(duration_s=75.0).loop.record
    result = run("supply.regulator_fail@0:flow_factor=3", duration_s=75.0)
    rec = result.loop.record
    assert np.all(rec.fill_effective[rec.fill] == 3.0)

    def rate(r):  # air per second of commanded filling over the step down at 52.5 s
        w = window(r, 52.5, 75.0)
        open_s = r.fill[w].sum() * r.sample_period_s
        return (r.cylinder_air_kg[w][0] - r.cylinder_air_kg[w][-1]) / open_s

    assert rate(rec) == pytest.approx(3.0 * rate(healthy), rel=0.25)


def test_a_leaking_chamber_loses_air_with_both_valves_closed():
    result = run(f"chamber.leak@{START}+20:fraction=0.05")
    rec = result.loop.record
    w = window(rec)
    assert np.all(rec.vent_effective[w & ~rec.vent] == 0.05)
    assert result.check("faults.recovery_s").outcome is not Outcome.INFO


def test_plant_and_sensor_faults_together_each_act():
    result = run(f"valve.fill_stuck_open@{START}+5", f"sensor.offset@{START}+20")
    rec = result.loop.record
    assert rec.fill_effective[window(rec, START, START + 5)].min() == 1.0
    assert set(w.kind for w in rec.faults) == {"valve.fill_stuck_open", "sensor.offset"}
    assert math.isfinite(result.check("faults.recovery_s").value)


def test_a_force_that_never_comes_back_fails_recovery_with_a_lower_bound():
    result = run("valve.fill_stuck_open@120+10", duration_s=150.0)
    m = result.check("faults.recovery_s")
    assert m.outcome is Outcome.FAIL and m.value > 15.0
    assert "lower bound" in m.detail and "valve.fill_stuck_open@120+10" in m.detail


def test_a_fault_inside_a_holds_approach_is_not_judged_as_in_band():
    # paper-step's hold from 52.5 s enters the band at about 56.5 s: a window inside the
    # approach (which settling excuses) has nothing to judge, never "stayed in the band".
    from hil.checks import Outcome
    from hil.faults import FaultSchedule, parse_fault
    from hil.runner.run import RunOptions, run_bench

    result = run_bench(RunOptions(duration_s=120.0, faults=FaultSchedule(
        (parse_fault("valve.fill_stuck_open@53+3"),))))
    m = result.check("faults.max_error_during_fault_lbf")
    assert m.outcome is Outcome.INFO and "approach" in m.detail, m.summary()
