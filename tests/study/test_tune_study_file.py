"""``hil tune --study FILE`` honours every setting of the study file that applies to a tune
(scenario, controller, deadbands, cases, root seed, duration, uncertainty), the command line
winning over it as in ``hil sweep``; what it cannot honour is refused in one line, exit 3."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path


def hil(*argv, cwd: Path, timeout: float = 180.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hil", *map(str, argv)], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)


STUDY = """\
scenario = "payload-change"
controllers = ["kf"]
deadbands_lbf = [8, 5]
cases = 3
root_seed = 77
duration_s = 20

[uncertainty]
noise_sigma_lbf = { uniform = [1.5, 2.5] }
"""


def test_every_field_of_the_study_file_is_used(tmp_path):
    study = tmp_path / "study.toml"
    study.write_text(STUDY)
    out = tmp_path / "tune.json"
    proc = hil("tune", "--study", study, "--pass-rate", "0.5", "--confidence", "0.5",
               "--workers", "1", "--json", out, cwd=tmp_path)
    assert proc.returncode in (0, 1, 2), proc.stdout + proc.stderr
    summary = json.loads(out.read_text())
    assert (summary["controller"], summary["scenario"], summary["root_seed"],
            summary["duration_s"]) == ("kf", "payload-change", 77, 20.0)
    assert summary["grid_lbf"] == [5.0, 8.0]
    assert summary["max_cases_per_deadband"] == 3
    assert max(row["cases"] for row in summary["curve"]) <= 3
    assert all(1.5 <= case["parameters"]["noise_sigma_lbf"] <= 2.5
               for case in summary["cases"])
    assert "KF on payload-change" in proc.stdout and "root seed 77" in proc.stdout


def test_the_command_line_wins_over_the_study_file(tmp_path):
    study = tmp_path / "study.toml"
    study.write_text(STUDY)
    out = tmp_path / "tune.json"
    proc = hil("tune", "--study", study, "--controller", "ma", "--seed", "5", "--cases", "2",
               "--deadbands", "8", "--duration", "10", "--pass-rate", "0.5",
               "--confidence", "0.5", "--workers", "1", "--json", out, cwd=tmp_path)
    assert proc.returncode in (0, 1, 2), proc.stdout + proc.stderr
    summary = json.loads(out.read_text())
    assert (summary["controller"], summary["root_seed"], summary["duration_s"],
            summary["grid_lbf"], summary["max_cases_per_deadband"]) == ("ma", 5, 10.0, [8.0], 2)
    assert summary["scenario"] == "payload-change"  # not given here: the file's


def test_a_study_of_two_controllers_needs_the_one_to_tune(tmp_path):
    study = tmp_path / "study.toml"
    study.write_text(STUDY.replace('["kf"]', '["ma", "kf"]'))
    proc = hil("tune", "--study", study, cwd=tmp_path, timeout=60)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    errors = [line for line in proc.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and "Traceback" not in proc.stderr
    assert "study.toml" in errors[0] and "controllers" in errors[0]
    assert "--controller" in errors[0]


def test_a_study_band_tune_cannot_send_is_refused_naming_it(tmp_path):
    study = tmp_path / "study.toml"
    study.write_text(STUDY.replace("[8, 5]", "[8, 0.001]"))
    proc = hil("tune", "--study", study, cwd=tmp_path, timeout=60)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert "study.toml" in proc.stderr and "deadbands_lbf[1]" in proc.stderr
