"""``hil tune --html``: the curve, typical and worst runs, the failed cases with their commands,
all in one file that reaches for nothing on the network."""

from __future__ import annotations

import base64
import re

import pytest

from hil.report.plots import png_size
from hil.report.tune import typical_and_worst, write_tune_report
from hil.study.tune import Settings, search
from hil.study.tune_cases import LocalCases

pytest.importorskip("matplotlib")


def test_the_report_shows_the_curve_the_runs_and_every_failed_case(tmp_path):
    settings = Settings(pass_rate=0.7, confidence=0.7, max_cases_per_deadband=8, budget=30,
                        batch=4)
    with LocalCases("kf", workers=2, duration_s=70) as runner:
        result = search(runner, [0.5, 1.25, 2.5], settings)
        summary = {"controller": "kf", "scenario": "paper-step", "root_seed": 0,
                   **result.to_dict()}
        out = write_tune_report(summary, tmp_path / "r" / "tune.html", runner=runner)
    page = out.read_text()
    assert "Smallest stable deadband" in page and "±1.25 lbf" in page
    images = re.findall(r'src="data:image/png;base64,([^"]+)"', page)
    # The curve, then per band a typical and (where it differs) a worst case.
    assert len(images) >= 1 + len(result.measured())
    assert all(png_size(base64.b64decode(i))[0] > 0 for i in images)
    failed = [c for c in summary["cases"] if c["verdict"] != "pass"]
    assert failed
    for case in failed:
        assert f"--seed {case['seed']} --duration 70</code>" in page
    assert "http://" not in page and "https://" not in page and "<script" not in page


def test_without_a_runner_the_page_says_there_are_no_time_series(tmp_path):
    from hil.study.tune import CaseOutcome

    def bench(deadband_lbf, indices):
        return [CaseOutcome(deadband_lbf, i, i, "pass" if deadband_lbf > 1 else "fail",
                            () if deadband_lbf > 1 else ("stability.limit_cycle_segments",),
                            command=f"hil run --deadband {deadband_lbf:g} --seed {i}")
                for i in indices]

    result = search(bench, [1.0, 2.0])
    summary = {"controller": "kf", "scenario": "paper-step", **result.to_dict()}
    page = write_tune_report(summary, tmp_path / "tune.html").read_text()
    assert "No time-series views" in page
    assert len(re.findall(r'src="data:image/png', page)) == 1  # the curve alone
    assert "<code>hil run --deadband 1 --seed 9</code>" in page


def test_the_typical_case_is_the_median_and_the_worst_fails_the_most():
    cases = [{"deadband_lbf": 1.0, "index": i, "seed": i, "verdict": v, "failed": f,
              "figures": {"stability.rms_error_lbf": r}}
             for i, (v, f, r) in enumerate([("pass", [], 0.3), ("pass", [], 0.1),
                                            ("fail", ["a"], 0.2), ("pass", [], 0.2),
                                            ("fail", ["a", "b"], 0.05)])]
    typical, worst = typical_and_worst(cases)
    assert typical["index"] == 3  # median RMS among the passing (most common verdict)
    assert worst["index"] == 4  # most failed checks beats a larger RMS error
