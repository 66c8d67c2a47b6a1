"""A fast ``hil_run`` the host stalled is run again: a stall never decides a HIL test."""

from __future__ import annotations

import json

import pytest
from conftest import run

pytest_plugins = ["pytester"]
#: The stall is real and the re-run must have none: never beside another test's load.
pytestmark = pytest.mark.wallclock

STALLED = """
import json
import time

from hil.runner.loop import ClosedLoop

_send, _calls = ClosedLoop._send_message, []


def _stalling_send(self, msg, t_s):
    # A real stall of the bench's thread, between two frames of its first run only: the stub's
    # watchdog (0.5 s of wall clock) closes the valves for it.
    _calls.append(t_s)
    if len(_calls) == 60:
        time.sleep(0.6)
    return _send(self, msg, t_s)


ClosedLoop._send_message = _stalling_send


def test_stalled_once(hil_run):
    result = hil_run("paper-step", controller="kf", deadband_lbf=2.5, duration_s=70.0)
    assert result.passed, result.summary()
    assert result.report["stalled_runs"] == 1
    print("FOLDER", result.report["stalled_runs"], len(_calls) > 400)
"""


def test_a_stalled_fast_run_is_run_again_and_says_so(pytester):
    pytester.makepyfile(test_stalled=STALLED)
    result = run(pytester, "-s", "--hil-out", str(pytester.path / "out"))
    result.assert_outcomes(passed=1)
    assert "FOLDER 1 True" in result.stdout.str()
    reports = list((pytester.path / "out").rglob("report.json"))
    assert len(reports) == 1
    document = json.loads(reports[0].read_text())
    assert document["stalled_runs"] == 1 and document["verdict"] == "pass"
