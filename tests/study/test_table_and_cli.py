"""A study streams its cases to a table as they finish; Ctrl-C keeps them; --resume runs the
rest; --json keeps the sweep's rows and adds the sampled parameters."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time

import pytest

from hil.cli import main
from hil.errors import ConfigError
from hil.runner.sweep import run_sweep
from hil.study.uncertainty import parse_uncertainty

UNCERTAIN = parse_uncertainty({"fill_rate_factor": {"uniform": [0.7, 1.3]},
                               "noise_sigma_lbf": {"values": [1.5, 3.0]}})
SETTINGS = dict(duration_s=20.0, root_seed=5, uncertainty=UNCERTAIN, workers=1)


def _outcomes(sweep):
    return {c["key"]: (c["seed"], c["parameters"], c["verdict"], c["failed"], c["openings"],
                       c["stability.rms_error_lbf"]) for c in sweep["cases"]}


def test_an_interrupted_study_keeps_what_finished_and_resume_runs_only_the_rest(tmp_path):
    table = tmp_path / "t.jsonl"
    whole = run_sweep(["ma", "kf"], [2.5], 4, **SETTINGS)
    assert whole["complete"] and whole["cases_finished"] == 8
    stop = threading.Event()
    first = []

    def on_result(result):
        first.append(result.case.key)
        if len(first) == 3:
            stop.set()

    part = run_sweep(["ma", "kf"], [2.5], 4, table=str(table), on_result=on_result, stop=stop,
                     **SETTINGS)
    assert not part["complete"] and part["cases_finished"] == 3
    assert len(table.read_text().splitlines()) == 1 + 3  # header and the three finished
    # A kill mid-write leaves half a line: resuming drops it and runs that case again.
    with table.open("a") as f:
        f.write('{"key": "kf|2.5|3", "contr')
    rest = []
    resumed = run_sweep(["ma", "kf"], [2.5], 4, table=str(table), resume=True,
                        on_result=lambda r: rest.append(r.case.key), **SETTINGS)
    assert resumed["complete"] and sorted(rest) == sorted(set(_outcomes(whole)) - set(first))
    assert _outcomes(resumed) == _outcomes(whole)
    lines = [json.loads(line) for line in table.read_text().splitlines()]
    assert [line["key"] for line in lines[1:]] == first + rest
    # More draws later: only the new ones run, the old rows are reused.
    more = []
    grown = run_sweep(["ma", "kf"], [2.5], 5, table=str(table), resume=True,
                      on_result=lambda r: more.append(r.case.key), **SETTINGS)
    assert sorted(more) == ["kf|2.5|4", "ma|2.5|4"] and grown["cases_finished"] == 10


def test_a_table_is_never_overwritten_nor_resumed_by_another_study(tmp_path):
    table = tmp_path / "t.jsonl"
    run_sweep(["kf"], [2.5], 1, table=str(table), **SETTINGS)
    with pytest.raises(ConfigError, match="exists; pass --resume"):
        run_sweep(["kf"], [2.5], 1, table=str(table), **SETTINGS)
    other = {**SETTINGS, "root_seed": 6}
    with pytest.raises(ConfigError, match=r"another study \(root_seed: 5 there, 6 now\)"):
        run_sweep(["kf"], [2.5], 1, table=str(table), resume=True, **other)
    with pytest.raises(ConfigError, match=r"expected a \.jsonl file"):
        run_sweep(["kf"], [2.5], 1, table=str(tmp_path / "t.csv"), **SETTINGS)


def test_sweep_json_keeps_its_rows_and_adds_the_parameters(tmp_path, capsys):
    study = tmp_path / "study.toml"
    study.write_text('controllers = ["kf"]\ndeadbands_lbf = [2.5]\ncases = 3\nroot_seed = 1\n'
                     "duration_s = 70\n[uncertainty]\nvent_rate_factor = { uniform = [0.8, 1.2] }"
                     "\n")
    out = tmp_path / "sweep.json"
    assert main(["sweep", "--study", str(study), "--workers", "1", "--json", str(out)]) == 0
    sweep = json.loads(out.read_text())
    assert sweep["uncertainty"] == {"vent_rate_factor": {"uniform": [0.8, 1.2]}}
    assert sweep["root_seed"] == 1 and len(sweep["cases"]) == 3
    for case in sweep["cases"]:
        for key in ("controller", "deadband_lbf", "seed", "verdict", "failed",
                    "stability.rms_error_lbf", "gas.waste_ratio", "checks", "parameters"):
            assert key in case
        assert 0.8 <= case["parameters"]["vent_rate_factor"] <= 1.2
        assert case["checks"]["stability.rms_error_lbf"] == case["stability.rms_error_lbf"]
        assert f"--seed {case['seed']}" in case["command"]
        assert "--param vent_rate_factor=" in case["command"]
    row = sweep["rows"][0]
    assert row["runs"] == 3 and row["paper_holds"] is None  # the paper is the nominal plant
    err = capsys.readouterr().err
    assert "sweep: 3/3 cases (100 %)" in err  # plain lines in a pipe, not a bar


def test_a_failing_cases_command_repeats_it_on_its_own(tmp_path):
    sweep = run_sweep(["kf"], [1.25], 2, **SETTINGS)
    case = sweep["cases"][1]
    argv = [*case["command"].split()[1:], "--out", str(tmp_path / "again"), "--no-dashboard"]
    code = main(argv)
    report = json.loads((tmp_path / "again" / "report.json").read_text())
    assert report["verdict"] == case["verdict"]
    assert code == {"pass": 0, "fail": 1, "inconclusive": 2}[case["verdict"]]
    assert report["parameters"] == case["parameters"] and report["seed"] == case["seed"]
    checks = {c["name"]: c["value"] for c in report["checks"]}
    assert checks["stability.rms_error_lbf"] == case["stability.rms_error_lbf"]
    # The sweep's HTML report lists every case that did not pass with that command.
    from hil.report.html import sweep_report_html

    page = sweep_report_html(sweep, b"")
    for other in sweep["cases"]:
        assert (other["command"].replace('"', "&quot;") in page) == (other["verdict"] != "pass")


@pytest.mark.slow
@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_ctrl_c_stops_a_sweep_promptly_and_keeps_the_finished_cases(tmp_path, signum, code):
    table = tmp_path / "t.jsonl"
    out = tmp_path / "sweep.json"
    argv = [sys.executable, "-m", "hil", "sweep", "--controller", "ma,kf", "--deadband",
            "2.5,1.25", "--seeds", "100", "--table", str(table), "--json", str(out),
            "--workers", "2"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # until a few cases are in the table
        if table.exists() and len(table.read_text().splitlines()) >= 4:
            break
        time.sleep(0.2)
    proc.send_signal(signum)
    sent = time.monotonic()
    stdout, stderr = proc.communicate(timeout=60)
    took = time.monotonic() - sent
    assert proc.returncode == code, stderr
    assert "Traceback" not in stderr and "interrupted:" in stderr and "--resume" in stderr
    rows = table.read_text().splitlines()[1:]
    sweep = json.loads(out.read_text())
    assert not sweep["complete"] and sweep["cases_total"] == 400
    assert 3 <= sweep["cases_finished"] == len(rows) < 400
    finished = {json.loads(r)["key"] for r in rows}
    assert finished == {c["key"] for c in sweep["cases"]}
    # The rest of 400 paper runs on two workers is minutes; the stop (about a second on an idle
    # machine) waits for no case to finish.
    assert took < 20
    assert "INTERRUPTED" in stdout  # the partial table says so
