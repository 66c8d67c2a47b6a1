"""Regressions from the first review: usage errors, setup failures, rounding, other rates."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from hil.checks import Outcome, Verdict, at_least
from hil.checks.measurement import Measurement
from hil.errors import ConfigError
from hil.runner.run import RunOptions, run_bench

HIL = [sys.executable, "-m", "hil"]


@pytest.mark.parametrize("argv", [
    ["run", "--deadband", "-1"],
    ["run", "--controller", "pid"],
    ["run", "--seed", "-1"],
    ["run", "--latency-ms", "-5"],
    ["sweep", "--deadband", "1,x"],
])
def test_usage_errors_exit_3_not_the_inconclusive_2(argv):
    done = subprocess.run([*HIL, *argv, "--no-dashboard"] if argv[0] == "run" else [*HIL, *argv],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 3, done.stderr
    assert "error:" in done.stderr and "Traceback" not in done.stderr


def test_an_unwritable_output_folder_fails_before_any_bus_or_stub(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    done = subprocess.run([*HIL, "run", "--out", str(blocker / "run"), "--no-dashboard"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 3
    assert "cannot write the run's files here" in done.stderr
    assert "not properly shut down" not in done.stderr and "Traceback" not in done.stderr


def test_a_bus_log_suffix_python_can_cannot_write_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"no writer for '\.xyz'; use one of \.asc, \.blf"):
        run_bench(RunOptions(out_dir=tmp_path, bus_log="bus.xyz", duration_s=1))


def test_a_bound_of_whole_sample_periods_is_not_failed_by_rounding():
    value = 20 * 0.05 - 19 * 0.05 - 1e-12  # an opening of one 20 Hz sample, built from k·period
    assert Measurement.judge("valves.min_on_time_s", value, "s", at_least(0.05)).passed
    assert not Measurement.judge("valves.min_on_time_s", 0.0499, "s", at_least(0.05)).passed


def test_the_stub_steps_by_the_load_cells_own_rate(tmp_path):
    profile = tmp_path / "paper-20hz.toml"
    profile.write_text('name = "paper-20hz"\n[loadcell]\nsample_rate_hz = 20.0\n')
    result = run_bench(RunOptions(controller="kf", deadband_lbf=1.25, plant=str(profile),
                                  duration_s=120, seed=2))
    assert result.loop.record.samples == 2400
    assert result.verdict is Verdict.PASS, result.summary()
    beats = np.diff(result.loop.record.heartbeat_t_s)
    assert np.allclose(beats, 1.0)  # 1 Hz in sample time, whatever the rate
    assert result.check("valves.min_on_time_s").outcome is Outcome.PASS


def test_hil_check_names_a_report_it_cannot_read(tmp_path):
    run_bench(RunOptions(controller="kf", duration_s=5, out_dir=tmp_path))
    (tmp_path / "report.json").write_text(json.dumps({"record": {}}))
    done = subprocess.run([*HIL, "check", str(tmp_path)], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 3
    assert "report.json" in done.stderr and "'record' section" in done.stderr
    (tmp_path / "report.json").unlink()
    (tmp_path / "bus.blf").write_bytes(b"LOGG" + b"\x00" * 40)
    done = subprocess.run([*HIL, "check", str(tmp_path)], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 3 and "bus.blf" in done.stderr, done.stderr
    assert "Traceback" not in done.stderr
