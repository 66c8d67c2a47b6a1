"""How a user asks for faults (scenario, command line, pytest), the catalogue they pick from,
and the one-line refusals, all before a bus opens (issue 9)."""

from __future__ import annotations

import csv
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from hil.dashboard.render import side_lines
from hil.errors import ConfigError
from hil.faults import FaultSchedule, catalogue, parse_fault
from hil.recorded import read_trace
from hil.runner.run import RunOptions, run_bench
from hil.scenarios import load_scenario
from hil.trace import LEGACY_COLUMNS

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs" / "faults.md"
HIL = [sys.executable, "-m", "hil"]

SCENARIO = """\
name = "faulty"
duration_s = 30.0
deadband_lbf = 2.5

[[faults]]
kind = "valve.fill_stuck_open"
at_s = 12.0
duration_s = 3.0

[[faults]]
kind = "sensor.offset"
at_s = 5.0
offset_lbf = 4.0
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "faulty.toml"
    path.write_text(text)
    return path


def test_a_scenario_lists_its_faults(tmp_path):
    scenario = load_scenario(write(tmp_path, SCENARIO))
    assert [w.spec() for w in scenario.faults] == [
        "valve.fill_stuck_open@12+3", "sensor.offset@5:offset_lbf=4"]


@pytest.mark.parametrize(("change", "message"), [
    (('kind = "sensor.offset"', 'kind = "sensor.ofset"'), r"unknown fault kind 'sensor\.ofset'"
     r"; did you mean sensor\.offset"),
    (("offset_lbf = 4.0", "offset_n = 4.0"), r"sensor\.offset does not take 'offset_n'; it "
     r"takes offset_lbf"),
    (("at_s = 5.0\n", ""), r"a fault needs kind and at_s"),
    (("duration_s = 3.0", "duration_s = -3.0"), r"expected duration_s > 0"),
])
def test_a_bad_fault_in_a_scenario_names_the_file_and_the_fault(tmp_path, change, message):
    path = write(tmp_path, SCENARIO.replace(*change))
    with pytest.raises(ConfigError, match=message) as caught:
        load_scenario(path)
    assert str(path) in str(caught.value) and "faults[" in str(caught.value)


def test_the_options_faults_come_after_the_scenarios(tmp_path):
    out = tmp_path / "run"
    result = run_bench(RunOptions(scenario=write(tmp_path, SCENARIO), controller="kf",
                                  out_dir=out,
                                  faults=FaultSchedule((parse_fault("sensor.noise@20+2"),))))
    assert [f["spec"] for f in result.report["faults"]] == [
        "valve.fill_stuck_open@12+3", "sensor.offset@5:offset_lbf=4", "sensor.noise@20+2:k=5"]
    with open(out / "trace.csv") as f:
        at = {row["t_s"]: row["faults"] for row in csv.DictReader(f)}
    assert at["12.0"] == "valve.fill_stuck_open+sensor.offset"
    assert at["20.0"] == "sensor.offset+sensor.noise"
    assert at["4.9"] == ""


def test_a_window_after_the_end_is_refused_before_anything_opens(tmp_path):
    out = tmp_path / "never"
    with pytest.raises(ConfigError, match=r"starts at 40 s, but the run lasts 30 s"):
        run_bench(RunOptions(scenario=write(tmp_path, SCENARIO), out_dir=out,
                             faults=FaultSchedule((parse_fault("sensor.stuck@40"),))))
    assert not out.exists()


@pytest.mark.parametrize(("spec", "message"), [
    ("sensor.stuk@1", "unknown fault kind 'sensor.stuk'"),
    ("sensor.offset@1:gain=2", "sensor.offset does not take 'gain'"),
    ("sensor.offset", "expected KIND@START"),
    ("sensor.spikes@1:probability=2", "expected <= 1, got 2"),
    ("sensor.offset@50", "starts at 50 s, but the run lasts 10 s"),
])
def test_hil_run_refuses_a_bad_fault_in_one_line(tmp_path, spec, message):
    out = tmp_path / "out"
    proc = subprocess.run([*HIL, "run", "--no-dashboard", "--duration", "10", "--out",
                           str(out), "--fault", spec], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 3, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and message in errors[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()


def test_hil_run_plays_repeated_faults(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run([*HIL, "run", "--no-dashboard", "--duration", "20", "--out",
                           str(out), "--fault", "sensor.fault_flag@5+2", "--fault",
                           "valve.vent_leak@10:fraction=0.1"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode in (0, 1), proc.stderr
    assert "safety.valve_open_during_sensor_fault_s" in proc.stdout
    text = (out / "report.json").read_text()
    assert '"spec": "sensor.fault_flag@5+2"' in text
    assert '"spec": "valve.vent_leak@10:fraction=0.1"' in text


def test_hil_faults_prints_every_kind_with_its_parameters_and_checks():
    proc = subprocess.run([*HIL, "faults"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = " ".join(proc.stdout.split())  # rich may wrap long lines
    for kind in catalogue().values():
        assert re.search(rf"(^| ){re.escape(kind.name)}( |$)", out), kind.name
        for p in kind.params:
            unit = f" {p.unit}" if p.unit else ""
            assert f"{p.name} = {p.default:g}{unit}" in out, (kind.name, p.name)
        for check in kind.exercises:
            assert check in out, (kind.name, check)
    assert f"{len(catalogue())} kinds" in out


def test_every_kind_exercises_checks_that_exist():
    from hil.checks import SPECS

    for kind in catalogue().values():
        assert kind.exercises, kind.name
        assert set(kind.exercises) <= set(SPECS), kind.name


def test_docs_document_every_kind_in_the_catalogue():
    text = DOCS.read_text(encoding="utf-8")
    for kind in catalogue().values():
        heading = f"### `{kind.name}`"
        assert heading in text, kind.name
        section = text.split(heading, 1)[1].split("\n### ", 1)[0]
        for p in kind.params:
            assert f"`{p.name}`" in section, (kind.name, p.name)
        assert "--fault " + kind.name in section or f'kind = "{kind.name}"' in section, \
            f"{kind.name}: no worked example"


def test_hil_run_fixture_takes_faults(hil_run):
    result = hil_run("paper-step", controller="kf", duration_s=20,
                     faults=["sensor.stuck@5+5"])
    assert [f["spec"] for f in result.raw.report["faults"]] == ["sensor.stuck@5+5"]


@pytest.mark.hil_fault("sensor.offset@5+3:offset_lbf=2")
def test_the_hil_fault_marker_adds_its_faults(hil_run):
    result = hil_run("paper-step", controller="kf", duration_s=20, faults=["sensor.gain@12"])
    assert [f["spec"] for f in result.raw.report["faults"]] == [
        "sensor.offset@5+3:offset_lbf=2", "sensor.gain@12:gain=1.3"]


def test_the_dashboard_shows_the_active_faults_and_when_they_end():
    loops = []
    run_bench(RunOptions(duration_s=10, faults=FaultSchedule((
        parse_fault("sensor.offset@2"), parse_fault("valve.vent_leak@9.8+0.5"),
        parse_fault("sensor.stuck@1+1")))), on_loop=loops.append)
    snap = loops[0].snapshot()
    assert snap.t_s == pytest.approx(9.9)
    assert snap.faults == (("sensor.offset", None), ("valve.vent_leak", 10.3))
    text = "\n".join(line.plain for line in side_lines(loops[0], snap, []))
    assert "sensor.offset" in text and "to the end" in text
    assert re.search(r"valve\.vent_leak\s+until 10\.3 s \(0\.4 s left\)", text), text


def test_a_trace_from_before_the_fault_columns_reads_with_their_defaults(tmp_path):
    path = tmp_path / "trace.csv"
    row = ["0.0", "30", "2.5", "29", "29.5", "", "0", "1", "0", "100", "1.0", "0.01", "", "0"]
    path.write_text(",".join(LEGACY_COLUMNS) + "\n" + ",".join(row) + "\n")
    (got,) = read_trace(path)
    assert got.vent and math.isnan(got.fill_effective) and not got.sensor_fault


@pytest.mark.parametrize("spec", [
    pytest.param(s, marks=pytest.mark.hil_fault(s), id=s)
    for s in ("sensor.stuck@5+3", "valve.fill_leak@5+3")])
def test_a_fault_matrix_by_parameter_marks(hil_run, spec):
    """The docs' fault matrix (docs/faults.md): one parameter per kind, each with its mark."""
    result = hil_run("paper-step", controller="kf", duration_s=20)
    assert [f["spec"].split(":")[0] for f in result.raw.report["faults"]] == [spec]
    assert not math.isnan(result.raw.check("faults.recovery_s").value)
