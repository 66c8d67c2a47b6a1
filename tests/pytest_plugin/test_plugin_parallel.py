"""Under pytest-xdist: each fast run on a virtual channel of its own; shared interfaces in turn."""

from __future__ import annotations

import json

from conftest import QUIET, junit_properties

from hil.pytest_plugin.locks import lock_path

pytest_plugins = ["pytester"]


def test_fast_runs_spread_over_workers_each_on_its_own_channel(pytester):
    pytester.makepyfile("""
        import pytest

        @pytest.mark.parametrize("seed", range(4))
        def test_run(hil_run, seed):
            result = hil_run("paper-step", controller="kf", deadband_lbf=5.0, duration_s=70,
                             seed=seed)
            assert result.passed, result.summary()
    """)
    result = pytester.runpytest(*QUIET, "-n", "2", "--junitxml=junit.xml")
    result.assert_outcomes(passed=4)
    buses = [json.loads(props["hil:run"])["description"].rsplit("bus ", 1)[1]
             for props in junit_properties(pytester.path / "junit.xml").values()]
    assert len(set(buses)) == 4, buses  # lockstep:hil-<pid>-<n>: one link per run
    assert len({bus.split("-")[1] for bus in buses}) == 2, buses  # in two worker processes


def test_tests_on_a_shared_interface_take_turns(pytester):
    # --dist each: both workers run the test at the same moment, on the same interface.
    pytester.makeconftest("""
        import os, time

        import pytest

        ARRIVED = pytest.StashKey[float]()

        def pytest_runtest_setup(item):
            item.stash[ARRIVED] = time.time()  # before the fixtures: before the lock
            open(f"arrived-{os.environ['PYTEST_XDIST_WORKER']}", "w").close()
    """)
    pytester.makepyfile("""
        import glob, json, os, time

        from conftest import ARRIVED

        def test_hold_the_interface(hil_bus, request):
            start = time.time()
            # Hold the interface until the other worker has arrived too (it then waits for
            # the lock), however late a loaded machine starts it: the two really contend.
            while len(glob.glob("arrived-*")) < 2 and time.time() < start + 60:
                time.sleep(0.01)
            time.sleep(0.2)
            end = time.time()
            name = os.environ["PYTEST_XDIST_WORKER"]
            with open(f"{name}.json", "w") as f:
                json.dump({"arrived": request.node.stash[ARRIVED], "start": start, "end": end}, f)
    """)
    result = pytester.runpytest(*QUIET, "-n", "2", "--dist", "each",
                                "--hil-bus", "serial:loop://")
    result.assert_outcomes(passed=2)
    a, b = sorted((json.loads(p.read_text()) for p in pytester.path.glob("gw*.json")),
                  key=lambda t: t["start"])
    assert b["arrived"] < a["end"], "the second did not arrive while the first held it"
    assert b["start"] >= a["end"], "both held the interface at once"
    assert lock_path("serial:loop://").name == "vbs-hil-serial-loop.lock"
    assert lock_path("serial:loop://").exists()
