"""A fast case the host stalled is run again: it is reproducible, so the stall never decides it.

The stall is real: the lock-step link sleeps 0.6 s once, in the bench's own thread, between two
LoadCells, so the stub's watchdog (0.5 s of wall clock) closes the valves and the run is
inconclusive (``timing.loadcell_gap_max_s``); the engine's second run of the same case has no
stall and gives the case's own verdict.
"""

from __future__ import annotations

import time

import pytest

from hil.bus.lockstep import LockstepBus
from hil.runner.run import STALL_RERUNS
from hil.study.engine import StudyCase, execute_case

#: The stall is real and the re-run must have none: never beside another test's load.
pytestmark = pytest.mark.wallclock

CASE = StudyCase("paper-step", "kf", 2.5, 0, {}, 70.0, 0)


def _stall_sends(monkeypatch, stalls: int) -> list[int]:
    """The link's 50th send of each of the first ``stalls`` runs sleeps 0.6 s first."""
    send, runs = LockstepBus.send, []
    connect = LockstepBus.connect

    def counting_connect(self, node):
        runs.append(0)
        connect(self, node)

    def stalling_send(self, msg, timeout=None):
        runs[-1] += 1
        if runs[-1] == 50 and len(runs) <= stalls:
            time.sleep(0.6)
        send(self, msg, timeout)

    monkeypatch.setattr(LockstepBus, "connect", counting_connect)
    monkeypatch.setattr(LockstepBus, "send", stalling_send)
    return runs


def test_a_case_the_host_stalled_once_is_run_again_and_judged(monkeypatch):
    runs = _stall_sends(monkeypatch, stalls=1)
    result = execute_case(CASE)
    assert len(runs) == 2
    assert result.verdict == "pass", result.failed
    assert result.values["timing.loadcell_gap_max_s"] < 0.4


def test_a_case_stalled_every_time_stays_inconclusive(monkeypatch):
    runs = _stall_sends(monkeypatch, stalls=99)
    result = execute_case(CASE)
    assert len(runs) == 1 + STALL_RERUNS
    assert result.verdict == "inconclusive"
    assert "timing.loadcell_gap_max_s" in result.failed
