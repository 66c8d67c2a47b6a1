"""``hil tune`` as a user runs it: a subprocess, a small budget, short runs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hil.study.seeds import draw
from hil.study.uncertainty import Uncertainty


def case_seed(root_seed: int, index: int) -> int:
    return draw(Uncertainty(), root_seed, index).seed


def hil(*argv: str, cwd: Path, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hil", *map(str, argv)], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)


# 70 s of the paper's scenario (past its first step at 52.5 s by more than the settling limit,
# so judged): the KF holds ±1.25 and ±2.5 and fails ±0.5 there, so the small search below has a
# known answer.
SMALL = ("--controller", "kf", "--deadbands", "0.5,1.25,2.5", "--duration", "70",
         "--pass-rate", "0.7", "--confidence", "0.7", "--cases", "12", "--budget", "40",
         "--batch", "4", "--workers", "2")


def test_a_small_tune_prints_the_answer_the_curve_and_writes_json(tmp_path):
    out = tmp_path / "out" / "tune.json"
    proc = hil("tune", *SMALL, "--json", out, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "smallest stable deadband: ±1.25 lbf" in proc.stdout
    assert "pass rate per deadband" in proc.stdout
    assert "failing checks below the answer:" in proc.stdout
    failing = next(line for line in proc.stdout.splitlines()
                   if "±0.5 lbf: 4/4 cases failed:" in line)
    assert "stability.min_time_in_band in 4" in failing
    summary = json.loads(out.read_text())
    assert summary["smallest_stable_deadband_lbf"] == 1.25
    assert summary["decided"] is True
    assert summary["paper_smallest_stable_deadband_lbf"] is None  # a cut run is not the paper's
    assert summary["cases_used"] <= 40
    rows = {r["deadband_lbf"]: r for r in summary["curve"]}
    assert rows[1.25]["status"] == "qualifies" and rows[0.5]["status"] == "fails"
    low, high = rows[1.25]["interval"]
    assert 0 < low < high == 1.0
    cases = summary["cases"]
    assert len(cases) == summary["cases_used"]
    first = next(c for c in cases if c["deadband_lbf"] == 0.5 and c["index"] == 0)
    assert first["seed"] == case_seed(0, 0)
    assert first["command"] == ("hil run --scenario paper-step --controller kf --deadband 0.5 "
                                f"--seed {case_seed(0, 0)} --duration 70")


def test_a_printed_command_repeats_its_case(tmp_path):
    out = tmp_path / "tune.json"
    assert hil("tune", *SMALL, "--json", out, cwd=tmp_path).returncode == 0
    case = next(c for c in json.loads(out.read_text())["cases"] if c["verdict"] != "pass")
    argv = case["command"].split()[1:]  # drop "hil"
    proc = hil(*argv, "--out", tmp_path / "again", cwd=tmp_path)
    assert proc.returncode == 1  # fail, as in the search
    report = json.loads((tmp_path / "again" / "report.json").read_text())
    failed = sorted(c["name"] for c in report["checks"] if c["outcome"] == "fail")
    assert failed == sorted(case["failed"])


def test_no_band_qualifying_exits_1_with_a_null_answer(tmp_path):
    out = tmp_path / "tune.json"
    proc = hil("tune", "--controller", "kf", "--deadbands", "0.5", "--duration", "60",
               "--pass-rate", "0.7", "--confidence", "0.7", "--batch", "4", "--json", out,
               cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    assert "smallest stable deadband: none in ±0.5..±0.5 lbf" in proc.stdout
    assert json.loads(out.read_text())["smallest_stable_deadband_lbf"] is None


@pytest.mark.parametrize(("argv", "message"), [
    (["--deadbands", "8..2"], "expected LO..HI with LO <= HI"),
    (["--deadbands", "0.001..2"], "expected a number >= 0.01"),
    (["--deadbands", "two"], "expected a number"),
    (["--deadbands", ","], "expected LO..HI or a comma-separated list"),
    (["--pass-rate", "1.5"], "strictly between 0 and 1"),
    (["--confidence", "0"], "strictly between 0 and 1"),
    (["--cases", "0"], "expected a whole number >= 1"),
    (["--method", "agresti"], "invalid choice"),
    (["--scenario", "no-such-scenario"], "no-such-scenario"),
    (["--json", "/dev/null/tune.json"], "--json"),
    (["--html", "/dev/null/tune.html"], "--html"),
])
def test_bad_options_are_one_line_errors_exit_3(tmp_path, argv, message):
    proc = hil("tune", "--controller", "kf", *argv, cwd=tmp_path, timeout=60)
    assert proc.returncode == 3, (proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr
    assert message in proc.stderr
    errors = [line for line in proc.stderr.splitlines() if "error" in line]
    assert len(errors) == 1
    assert not list(tmp_path.iterdir())  # nothing written, nothing run


def test_the_controller_is_required_and_named(tmp_path):
    proc = hil("tune", cwd=tmp_path, timeout=60)
    assert proc.returncode == 3
    assert "--controller" in proc.stderr
    proc = hil("tune", "--controller", "external", cwd=tmp_path, timeout=60)
    assert proc.returncode == 3
    assert "invalid choice: 'external'" in proc.stderr


def test_ctrl_c_keeps_what_finished_and_exits_130(tmp_path):
    import signal
    import time

    out = tmp_path / "tune.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil", "tune", "--controller", "kf", "--duration", "60",
         "--workers", "2", "--json", str(out)], cwd=tmp_path, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    try:
        for line in proc.stdout:  # the header, then a line per batch
            if "passed" in line:
                break
        proc.send_signal(signal.SIGINT)
        sent = time.monotonic()
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert time.monotonic() - sent < 30  # a batch of ten one-minute runs, not the budget
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert "interrupted after" in stdout
    summary = json.loads(out.read_text())
    assert summary["interrupted"] is True and summary["decided"] is False
    assert summary["cases_used"] >= 10


def test_the_papers_own_bands_are_the_ones_of_its_table():
    from hil.cli.tune import paper_smallest

    assert (paper_smallest("ma"), paper_smallest("kf")) == (5.0, 1.25)


def test_tune_judges_by_the_bench_configs_limits(tmp_path, monkeypatch):
    # hil run and hil sweep judge by them: a tune that did not would call a band stable that
    # every run of it fails.
    monkeypatch.delenv("VBS_HIL_CONFIG", raising=False)
    (tmp_path / "vbs-hil.toml").write_text('[limits]\n"stability.rms_error_lbf" = 0.01\n')
    proc = hil("tune", "--controller", "kf", "--deadbands", "8", "--duration", "60",
               "--cases", "10", "--pass-rate", "0.5", "--confidence", "0.5", "--workers", "1",
               cwd=tmp_path)
    assert proc.returncode == 1, proc.stdout + proc.stderr  # no band qualifies
    assert "stability.rms_error_lbf" in proc.stdout


def test_cases_the_bench_cannot_run_stop_tune_instead_of_failing_the_band(tmp_path):
    # A supply below the ambient pressure at 20 m: every case is an error, which said "±8 lbf
    # fails, no band qualifies" (exit 1) and blamed the controller.
    study = tmp_path / "bad.toml"
    study.write_text('[uncertainty]\nsupply_pressure_bar = { uniform = [1.5, 3.0] }\n'
                     'depth_m = 20.0\n')
    proc = hil("tune", "--controller", "kf", "--deadbands", "5,8", "--duration", "30",
               "--cases", "10", "--workers", "1", "--study", study, cwd=tmp_path)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert "could not run" in proc.stderr and "Traceback" not in proc.stderr
