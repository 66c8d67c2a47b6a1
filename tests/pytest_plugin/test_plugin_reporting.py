"""What a user reads: the failure message, the terminal summary, the JUnit XML, the artefacts.

The brief of the plugin: a user writes the documented example in a new file, runs it, and reads
from the failure message alone which limit their controller broke.
"""

from __future__ import annotations

import json

from conftest import check_property, failing_docs_example, junit_properties, run

pytest_plugins = ["pytester"]


def test_the_docs_example_failing_names_the_check_its_value_limit_and_time(pytester):
    pytester.makepyfile(test_new_file=failing_docs_example())
    result = run(pytester, "--junitxml=junit.xml", "--hil-out=hil-out")
    result.assert_outcomes(failed=1)
    # The assertion message: the run, then each failed check with value, unit, limit and when.
    result.stdout.fnmatch_lines([
        "E * hil run paper-step (controller ma, deadband ±1.25 lbf, seed 0, fast clock, bus "
        "lockstep:*): verdict fail",
        "E * stability.limit_cycle_segments = * count (limit <= 0): FAIL at t = * s; hold at "
        "* oscillates: *",
        "E * valves.max_opens_per_min = * 1/min (limit <= 10): FAIL at t = * s; * valve "
        "openings in the busiest 60 s window",
        "E * files: *hil-out/test_new_file.py/test_kalman_holds_the_tightest_band/"
        "paper-step-ma-1.25lbf-seed0",
    ])
    # The terminal summary lists the failed test's failed checks again, at the end.
    result.stdout.fnmatch_lines([
        "*= hil checks of failed tests =*",
        "test_new_file.py::test_kalman_holds_the_tightest_band",
        "  hil run paper-step (controller ma, *): verdict fail, * of * checks failed",
        "    stability.limit_cycle_segments = * count (limit <= 0): FAIL at t = *",
        "    files: *paper-step-ma-1.25lbf-seed0",
        "*short test summary info*",
    ])
    # Each failed check is a JUnit property of its own, in full: name, value, limit, unit,
    # outcome, when and why; the passing ones are name=value on one line.
    cases = junit_properties(pytester.path / "junit.xml")
    props = cases["test_kalman_holds_the_tightest_band"]
    cycle = check_property(props, "stability.limit_cycle_segments")
    assert cycle["name"] == "stability.limit_cycle_segments"
    assert cycle["outcome"] == "fail" and cycle["limit"] == "<= 0" and cycle["unit"] == "count"
    assert cycle["value"] >= 2 and cycle["at_s"] is not None and cycle["detail"]
    assert check_property(props, "valves.interlock_violations") == {
        "name": "valves.interlock_violations", "value": 0.0, "outcome": "pass"}
    described = json.loads(props["hil:run"])
    assert described["verdict"] == "fail"
    # The run's files are in the test's own folder under --hil-out.
    folder = pytester.path / described["out_dir"]
    assert {"report.json", "trace.csv", "bus.blf"} <= {p.name for p in folder.iterdir()}
    report = json.loads((folder / "report.json").read_text())
    assert report["verdict"] == "fail" and report["controller"]["kind"] == "ma"
    # The XML names every check the run failed, each in full, and no other in full; the rest
    # (every check with its unit, limit and when) is in the report.json it points to.
    failed = {c["name"] for c in report["checks"] if c["outcome"] == "fail"}
    assert len(failed) >= 2 and described["failed"] == len(failed)
    assert pytester.path / described["report"] == folder / "report.json"
    in_full = {name.split(":", 1)[1]: json.loads(value) for name, value in props.items()
               if name.startswith("hil:") and name not in ("hil:run", "hil:passed", "hil:info")}
    assert {n for n, c in in_full.items() if c["outcome"] == "fail"} == failed
    assert all(c["value"] is None and c["detail"] for c in in_full.values()
               if c["outcome"] != "fail")  # not judged, and why
    passed = {c["name"] for c in report["checks"] if c["outcome"] == "pass"}
    assert {item.split("=")[0] for item in props["hil:passed"].split("; ")} == passed
    assert described["checks"] == len(report["checks"])


def test_an_inconclusive_run_names_the_check_that_made_it_so_in_the_junit_xml(pytester):
    # A bench self-check that fails makes the run inconclusive (the bench, not the controller):
    # a JUnit reader sees the verdict and the check that judged the bench, not a pass.
    pytester.makepyfile("""
        def test_bench_late(hil_run):
            result = hil_run("paper-step", controller="kf", deadband_lbf=5.0, duration_s=70,
                             limits={"timing.bench_schedule_error_p99_us": -1.0})
            assert result.passed, result.summary()
    """)
    result = run(pytester, "--junitxml=junit.xml")
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines([
        "  hil run paper-step (controller kf, *): verdict inconclusive, 1 of * checks failed",
        "    timing.bench_schedule_error_p99_us = 0 us (limit <= -1): FAIL*"])
    props = junit_properties(pytester.path / "junit.xml")["test_bench_late"]
    described = json.loads(props["hil:run"])
    assert described["verdict"] == "inconclusive" and described["failed"] == 1
    late = check_property(props, "timing.bench_schedule_error_p99_us")
    assert late["outcome"] == "fail" and late["limit"] == "<= -1" and late["unit"] == "us"
    assert "timing.bench_schedule_error_p99_us" not in props["hil:passed"]
    assert check_property(props, "timing.missed_replies")["outcome"] == "pass"


def test_a_check_judged_again_moves_between_the_compact_line_and_its_own_property(pytester):
    pytester.makepyfile("""
        def test_rejudged(hil_run):
            result = hil_run("paper-step", controller="kf", deadband_lbf=5.0, duration_s=60,
                             limits={"timing.missed_replies": -1})
            assert not result.passed
            assert result.check("timing.missed_replies", at_most=0)  # passes now
            assert result.check("valves.interlock_violations", at_least=1)  # fails now
    """)
    result = run(pytester, "--junitxml=junit.xml")
    result.assert_outcomes(failed=1)
    props = junit_properties(pytester.path / "junit.xml")["test_rejudged"]
    assert "hil:timing.missed_replies" not in props
    assert "timing.missed_replies=0" in props["hil:passed"].split("; ")
    interlock = check_property(props, "valves.interlock_violations")
    assert interlock["outcome"] == "fail" and interlock["limit"] == ">= 1"
    assert "valves.interlock_violations" not in props["hil:passed"]


def test_an_overridden_limit_fails_with_its_own_bound_and_replaces_the_property(pytester):
    pytester.makepyfile("""
        def test_tighter(hil_run):
            result = hil_run("paper-step", controller="kf", deadband_lbf=5.0, duration_s=120)
            assert result.passed
            assert result.check("valves.max_opens_per_min", at_most=0.5)
    """)
    result = run(pytester, "--junitxml=junit.xml")
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines([
        "E * assert valves.max_opens_per_min = * 1/min (limit <= 0.5): FAIL at t = * s; *",
        "    valves.max_opens_per_min = * 1/min (limit <= 0.5): FAIL at t = *",
    ])
    props = junit_properties(pytester.path / "junit.xml")["test_tighter"]
    opens = check_property(props, "valves.max_opens_per_min")
    assert opens["limit"] == "<= 0.5" and opens["outcome"] == "fail"
    assert json.loads(props["hil:run"])["verdict"] == "pass"  # by the run's own limits


def test_own_measurements_and_a_second_run_are_reported_too(pytester):
    pytester.makepyfile("""
        def test_two(hil_run, hil_measure):
            a = hil_run("paper-step", controller="kf", deadband_lbf=5.0, duration_s=60)
            b = hil_run("paper-step", controller="kf", deadband_lbf=5.0, duration_s=60, seed=1)
            assert a.out_dir != b.out_dir and b.label.endswith("seed1")
            assert hil_measure("filter.lag_s", 0.95, "s", at_most=0.3, at_s=52.5,
                               detail="moving average on the steps")
    """)
    result = run(pytester, "--junitxml=junit.xml")
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines([
        "E * assert filter.lag_s = 0.95 s (limit <= 0.3): FAIL at t = 52.5 s; moving average "
        "on the steps"])
    props = junit_properties(pytester.path / "junit.xml")["test_two"]
    assert check_property(props, "filter.lag_s")["outcome"] == "fail"
    assert json.loads(props["hil[2]:run"])["run"] == "paper-step-kf-5lbf-seed1"
    assert check_property(props, "timing.missed_replies", run=2)["outcome"] == "pass"


def test_a_conftest_adjusts_the_limits_through_the_hook(pytester):
    pytester.makeconftest("""
        def pytest_hil_limits(item, scenario, controller, deadband_lbf):
            assert scenario == "paper-step" and deadband_lbf == 5.0
            return {"valves.max_opens_per_min": 0.5, "gas.waste_ratio": 50.0}
    """)
    pytester.makepyfile("""
        def test_bench_limits(hil_run):
            result = hil_run("paper-step", controller="kf", deadband_lbf=5.0, duration_s=70)
            assert str(result.check("gas.waste_ratio").limit) == "<= 50"
            mine = hil_run("paper-step", controller="kf", deadband_lbf=5.0, duration_s=70,
                           limits={"valves.max_opens_per_min": 10})
            assert mine.passed, mine.summary()  # the test's own limits win over the hook's
            assert result.passed, result.summary()
    """)
    result = run(pytester)
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["E * valves.max_opens_per_min = * (limit <= 0.5): FAIL*"])


def test_the_dashboard_shows_progress(pytester, monkeypatch):
    # Under xdist the outer worker's variable would make the inner run think it is a worker.
    monkeypatch.delenv("PYTEST_XDIST_WORKER", raising=False)
    pytester.makepyfile("""
        def test_watch(hil_run):
            assert hil_run("paper-step", controller="kf", deadband_lbf=5.0).passed
    """)
    result = run(pytester, "--hil-dashboard")
    result.assert_outcomes(passed=1)
    # The first progress line may follow pytest's file name on the same line: a fast run can
    # print it before pytest's newline.
    result.stdout.fnmatch_lines(["*t= *s  setpoint *  true *  estimate * lbf*"])


def test_a_check_the_record_could_not_answer_gets_a_property_of_its_own():
    # An unknown answer stops a pass; with no limit of its own it went into the compact info
    # line, its reason lost, and counted as neither failed nor not judged.
    from hil.checks import Measurement
    from hil.pytest_plugin.result import RunEntry

    unknown = Measurement.unknown_answer("stability.min_time_in_band", "ratio", None,
                                         "unknown: the hold ended before the band")
    entry = RunEntry(1, "paper-step", "test", None, "inconclusive", {unknown.name: unknown})
    props = dict(entry.properties())
    assert json.loads(props["hil:stability.min_time_in_band"])["detail"].startswith("unknown")
    assert json.loads(props["hil:run"])["not_judged"] == 1
    assert "hil:info" not in props
