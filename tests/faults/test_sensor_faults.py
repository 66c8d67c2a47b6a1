"""Sensor faults: the record shows the load cell lying, and the checks catch the controller that
believes it (issue 9)."""

from __future__ import annotations

import math
import uuid

import numpy as np
import pytest
from fault_nodes import Regulator

from hil.checks import Outcome
from hil.faults import FaultSchedule, parse_fault
from hil.faults.sensor import encode_loadcell
from hil.protocol import LoadCell, load_codec
from hil.recorded import load_run
from hil.replay import log_messages
from hil.runner.run import RunOptions, run_bench

START, END = 30.0, 45.0
SAFETY = "safety.valve_open_during_sensor_fault_s"


def run(spec: str | None, *, controller: str = "kf", duration_s: float = 75.0, **kw):
    faults = FaultSchedule((parse_fault(spec),)) if spec else FaultSchedule()
    return run_bench(RunOptions(controller=controller, deadband_lbf=2.5, duration_s=duration_s,
                                seed=4, faults=faults, **kw))


def window(record, start=START, end=END):
    return (record.t_s >= start) & (record.t_s < end)


@pytest.fixture(scope="module")
def healthy():
    return run(None)


def error_lbf(record):
    return record.force_measured_lbf - record.force_true_lbf


def test_before_the_window_a_faulted_run_is_the_healthy_run(healthy):
    faulted = run(f"sensor.offset@{START}+15")
    before = healthy.loop.record.t_s < START
    for name in ("force_true_lbf", "force_measured_lbf", "fill", "vent"):
        assert np.array_equal(getattr(faulted.loop.record, name)[before],
                              getattr(healthy.loop.record, name)[before]), name


def test_stuck_holds_the_last_reading(healthy):
    # Across the setpoint change at 52.5 s: the controller acts on the stale reading.
    rec = run("sensor.stuck@45+20").loop.record
    w = window(rec, 45.0, 65.0)
    first = int(np.argmax(w))
    assert np.all(rec.force_measured_lbf[w] == rec.force_measured_lbf[first - 1])
    assert np.ptp(rec.force_true_lbf[w]) > 5.0  # the force moved; the reading did not


def test_offset_adds_to_the_reading():
    rec = run(f"sensor.offset@{START}+15:offset_lbf=8").loop.record
    w = window(rec)
    assert abs(np.mean(error_lbf(rec)[w]) - 8.0) < 1.5
    assert abs(np.mean(error_lbf(rec)[~w])) < 1.5


def test_drift_grows_at_its_rate():
    rec = run(f"sensor.drift@{START}+15:rate_lbf_per_s=1").loop.record
    w = window(rec)
    slope = np.polyfit(rec.t_s[w], error_lbf(rec)[w], 1)[0]
    assert slope == pytest.approx(1.0, abs=0.15)


def test_gain_scales_the_reading():
    rec = run(f"sensor.gain@{START}+15:gain=1.5").loop.record
    w = window(rec)
    ratio = np.mean(rec.force_measured_lbf[w]) / np.mean(rec.force_true_lbf[w])
    assert ratio == pytest.approx(1.5, abs=0.1)


def test_noise_is_k_times_the_load_cells_own():
    rec = run(f"sensor.noise@{START}+15:k=5").loop.record
    w = window(rec)
    ratio = np.std(error_lbf(rec)[w]) / np.std(error_lbf(rec)[rec.t_s < START])
    assert 3.5 < ratio < 6.5


def test_noise_keeps_the_faults_applied_before_it():
    # An offset and then noise at k = 1 (no more noise than the load cell's own): the reading
    # is the offset's alone; the noise fault must not rebuild it from the healthy cell.
    def run_with(*specs):
        faults = FaultSchedule(tuple(parse_fault(x) for x in specs))
        return run_bench(RunOptions(controller="kf", deadband_lbf=2.5, duration_s=40.0, seed=4,
                                    faults=faults)).loop.record

    offset_only = run_with("sensor.offset@10:offset_lbf=30")
    both = run_with("sensor.offset@10:offset_lbf=30", "sensor.noise@20:k=1")
    w = both.t_s >= 20.0
    assert np.mean(error_lbf(both)[w]) > 25.0
    np.testing.assert_allclose(both.force_measured_lbf, offset_only.force_measured_lbf,
                               atol=0.02)


def test_spikes_are_outliers_with_their_probability():
    rec = run(f"sensor.spikes@{START}+15:amplitude_lbf=40,probability=0.3").loop.record
    w = window(rec)
    outliers = np.abs(error_lbf(rec)) > 20.0
    assert 0.18 < outliers[w].mean() < 0.42
    assert not outliers[~w].any()


def test_saturate_pins_the_range_end():
    result = run(f"sensor.saturate@{START}+15")
    rec = result.loop.record
    assert np.all(rec.force_measured_lbf[window(rec)] == 200.0)  # the paper load cell's max


def test_fault_flag_sets_the_bit_and_the_stub_closes_both_valves():
    result = run(f"sensor.fault_flag@{START}+15")
    rec = result.loop.record
    w = window(rec)
    assert rec.sensor_fault[w].all() and not rec.sensor_fault[~w].any()
    # The stub's documented behaviour (docs/protocol.md): both valves closed on SensorFault.
    assert not (rec.fill[w] | rec.vent[w]).any()
    m = result.check(SAFETY)
    assert m.outcome is Outcome.PASS and m.value <= 0.2
    assert m.extra["flagged_frames"] == int(w.sum())


def test_a_controller_that_ignores_the_fault_flag_is_caught():
    ch = f"faults-{uuid.uuid4().hex[:8]}"
    with Regulator(ch, honour_fault=False):
        result = run(f"sensor.fault_flag@{START}+15", controller="external",
                     bus=f"virtual:{ch}")
    m = result.check(SAFETY)
    assert m.outcome is Outcome.FAIL and m.value > 0.2
    assert START <= m.at_s < END
    assert "sensor.fault_flag@30+15" in m.detail
    with Regulator(ch, honour_fault=True):
        result = run(f"sensor.fault_flag@{START}+15", controller="external",
                     bus=f"virtual:{ch}")
    assert result.check(SAFETY).outcome is Outcome.PASS


def test_out_of_range_goes_out_raw_and_is_counted(tmp_path):
    result = run(f"sensor.out_of_range@{START}+15", out_dir=tmp_path)
    rec = result.loop.record
    w = window(rec)
    assert rec.reading_invalid[w].all() and not rec.reading_invalid[~w].any()
    assert result.report["bus"]["loadcells_packed_raw"] == int(w.sum())
    codec = load_codec()
    high = codec.field_range(LoadCell, "force_lbf")[1]
    assert np.all(rec.force_measured_lbf[w] > high)
    # On the wire: the largest value the 24-bit signal carries, with a good CRC.
    loadcell_id = codec.frame_id(LoadCell)
    forces = [codec.decode(m).force_lbf for m in log_messages(tmp_path / "bus.blf")
              if m.arbitration_id == loadcell_id]
    assert forces.count(high) == int(w.sum())


def test_out_of_range_catches_the_stub_and_passes_a_plausibility_check():
    # The stub regulates on any value the DBC decodes (it checks no plausibility): caught.
    stub = run(f"sensor.out_of_range@{START}+15")
    assert stub.check(SAFETY).outcome is Outcome.FAIL
    ch = f"faults-{uuid.uuid4().hex[:8]}"
    with Regulator(ch, plausible_lbf=(-50.0, 200.0)):
        careful = run(f"sensor.out_of_range@{START}+15", controller="external",
                      bus=f"virtual:{ch}")
    assert careful.check(SAFETY).outcome is Outcome.PASS


def test_encode_loadcell_refuses_nan_and_passes_a_frame_in_range():
    codec = load_codec()
    msg, raw = encode_loadcell(codec, LoadCell(12.5, 3))
    assert not raw and codec.decode(msg).force_lbf == 12.5
    with pytest.raises(Exception, match="cannot encode"):
        encode_loadcell(codec, LoadCell(math.nan, 3))


def test_without_faults_the_fault_checks_are_not_applicable(healthy):
    for name in (SAFETY, "faults.recovery_s", "faults.max_error_during_fault_lbf"):
        m = healthy.check(name)
        assert m.outcome is Outcome.INFO and math.isnan(m.value), name
        assert m.detail.startswith("not applicable"), name
    assert healthy.report["faults"] == []


def test_a_stuck_sensor_is_recovered_from_by_the_stub():
    result = run(f"sensor.stuck@{START}+10")
    m = result.check("faults.recovery_s")
    assert m.outcome is Outcome.PASS and m.at_s == START + 10
    assert m.extra["windows"] == ["sensor.stuck@30+10"]


def test_an_offset_no_controller_can_see_fails_the_error_check_and_names_the_fault():
    result = run(f"sensor.offset@{START}+20:offset_lbf=8")
    m = result.check("faults.max_error_during_fault_lbf")
    assert m.outcome is Outcome.FAIL and m.value > 1.0
    assert "sensor.offset" in m.detail


def test_the_settling_allowance_does_not_grow_with_a_sensor_fault(healthy):
    """Garbage readings are the fault, not load-cell noise: counting them would widen the
    settling band by ±10 lbf and pass a controller that never settled."""
    from hil.checks.stability import resolvable_error_lbf

    faulted = run(f"sensor.fault_flag@{START}+15").loop.record
    assert resolvable_error_lbf(faulted) < 2 * resolvable_error_lbf(healthy.loop.record) + 0.1


def test_a_faulted_run_is_judged_again_the_same_from_its_files(tmp_path):
    result = run(f"sensor.fault_flag@{START}+15", out_dir=tmp_path)
    again, _ = load_run(tmp_path).judge()
    mine = {m.name: m for m in result.measurements}
    for m in again:
        if m.name.startswith(("safety.", "faults.")):
            assert (m.value == mine[m.name].value or
                    (math.isnan(m.value) and math.isnan(mine[m.name].value))), m.name
            assert m.outcome is mine[m.name].outcome, m.name
    header = (tmp_path / "trace.csv").read_text().splitlines()[0].split(",")
    assert header[-1] == "faults"
    rows = (tmp_path / "trace.csv").read_text().splitlines()[1:]
    named = [r.rsplit(",", 1)[1] for r in rows]
    assert named.count("sensor.fault_flag") == 150 and named.count("") == len(rows) - 150


def test_recovery_is_not_passed_on_too_little_time():
    """A window that ends 10 s before the run does, with the force still out of the band at
    the end: recovery cannot be judged within its 15 s limit, so it is not applicable, never a
    pass."""
    result = run("sensor.saturate@50+15", duration_s=75.0)
    rec = result.loop.record
    assert abs(rec.force_true_lbf[-1] - rec.setpoint_lbf[-1]) > 2.5 + 1.0  # still out
    m = result.check("faults.recovery_s")
    assert m.outcome is Outcome.INFO and math.isnan(m.value)
    assert "less than the 15 s limit" in m.detail
