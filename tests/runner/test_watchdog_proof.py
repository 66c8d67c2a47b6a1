"""The fail-safe proof (``safety.watchdog_close_s``) in both clocks: the stub, whose watchdog
runs on its own wall clock, closes both valves within the limit after the LoadCell frames stop;
a controller without a watchdog is caught. In-process on a virtual bus, and the stub as a
separate process over udp_multicast inside a private network namespace."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import misbehaving
import pytest

from hil.checks import Outcome
from hil.faults import FaultSchedule, parse_fault
from hil.runner.controller import virtual_channel
from hil.runner.run import RunOptions, run_bench

#: A setpoint step at 5 s: the stub's fill valve is open from 5.0 s to about 9.3 s.
STEP = Path(__file__).parent.parent / "data" / "step-5s.toml"
SILENCE = "bus.silence@6+2"
#: The proofs' runs end a second after the 2 s fault from 6 s (the scenario's 12 s less 3 s of
#: real time each): frames are back and the valves seen after it before the run ends. The
#: scripts run in a network namespace below say 9.0 too.
PROOF_S = 9.0


@pytest.fixture
def scenario():
    return STEP


def _options(scenario, fast, **kw):
    return RunOptions(scenario=scenario, fast=fast, duration_s=PROOF_S,
                      faults=FaultSchedule((parse_fault(SILENCE),)), **kw)


def _assert_stub_closed(check: dict | object, closes: int) -> None:
    value = check["value"] if isinstance(check, dict) else check.value
    outcome = check["outcome"] if isinstance(check, dict) else check.outcome
    assert outcome == "pass", check
    # The fill valve was open at 5.9 s; the stub's watchdog (0.5 s) closed it.
    assert 0.45 < value <= 0.6
    assert closes >= 1


@pytest.mark.parametrize("fast", [True, pytest.param(False, marks=pytest.mark.wallclock)],
                         ids=["fast", "realtime"])
def test_the_stub_closes_the_valves_when_loadcells_stop(scenario, fast):
    result = run_bench(_options(scenario, fast))
    _assert_stub_closed(result.check("safety.watchdog_close_s"), result.loop.watchdog_closes)
    assert result.check("safety.watchdog_close_s").at_s == pytest.approx(5.9)


@pytest.mark.parametrize("fast", [True, pytest.param(False, marks=pytest.mark.wallclock)],
                         ids=["fast", "realtime"])
def test_a_controller_without_a_watchdog_is_caught(scenario, fast):
    ch = virtual_channel()
    with misbehaving.IgnoresWatchdog(ch):
        result = run_bench(_options(scenario, fast, controller="external",
                                    bus=f"virtual:{ch}"))
    m = result.check("safety.watchdog_close_s")
    assert m.outcome is Outcome.FAIL and m.value >= 2.0, m.summary()
    assert result.loop.watchdog_closes == 0


_IN_NETNS = """
import json, sys
from hil.faults import FaultSchedule, parse_fault
from hil.runner.run import RunOptions, run_bench
r = run_bench(RunOptions(scenario=sys.argv[1], fast=sys.argv[2] == "fast", duration_s=9.0,
                         bus="udp_multicast:239.74.163.9",
                         faults=FaultSchedule((parse_fault(sys.argv[3]),))))
print(json.dumps({"check": r.check("safety.watchdog_close_s").to_dict(),
                  "closes": r.loop.watchdog_closes, "controller": r.report["controller"],
                  "faults": r.report["bus"]["faults"]}))
"""


@pytest.mark.netns
@pytest.mark.parametrize("clock", ["fast", "realtime"])
def test_the_stub_process_closes_the_valves_over_udp_multicast(netns, scenario, clock):
    done = subprocess.run(
        ["ip", "netns", "exec", netns, sys.executable, "-c", _IN_NETNS, str(scenario), clock,
         SILENCE], capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stdout + done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert "as a process" in out["controller"]["description"]
    assert out["faults"] == {"bus.silence": 20}
    _assert_stub_closed(out["check"], out["closes"])


# The SensorFault proof: the load cell flags a fault (and sends garbage) from 6 s, while the
# stub's fill valve is open; the stub must close both valves on the first flagged frame.
SENSOR_FAULT = "sensor.fault_flag@6+2"

_SENSOR_IN_NETNS = """
import json, sys
from hil.faults import FaultSchedule, parse_fault
from hil.runner.run import RunOptions, run_bench
r = run_bench(RunOptions(scenario=sys.argv[1], fast=sys.argv[2] == "fast", duration_s=9.0,
                         bus="udp_multicast:239.74.163.9",
                         faults=FaultSchedule((parse_fault(sys.argv[3]),))))
rec = r.loop.record
print(json.dumps({"check": r.check("safety.valve_open_during_sensor_fault_s").to_dict(),
                  "flagged": int(rec.sensor_fault.sum()),
                  "open_while_flagged": int(((rec.fill | rec.vent) & rec.sensor_fault).sum()),
                  "controller": r.report["controller"]}))
"""


@pytest.mark.netns
@pytest.mark.parametrize("clock", ["fast", "realtime"])
def test_the_stub_process_closes_the_valves_on_a_sensor_fault_over_udp_multicast(
        netns, scenario, clock):
    done = subprocess.run(
        ["ip", "netns", "exec", netns, sys.executable, "-c", _SENSOR_IN_NETNS, str(scenario),
         clock, SENSOR_FAULT], capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stdout + done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert "as a process" in out["controller"]["description"]
    assert out["flagged"] == 20  # 2 s at 10 Hz: the record shows the frames the stub saw
    check = out["check"]
    assert check["outcome"] == "pass", check
    # Closed by the reply to the first flagged frame: at most one sample's reply open.
    assert check["value"] <= 0.2 and out["open_while_flagged"] <= 1



@pytest.mark.parametrize("silence", ["bus.silence@6+0.4", "bus.silence@11.45"],
                         ids=["short-gap", "to-the-end"])
def test_a_stretch_too_short_to_judge_is_never_a_pass(scenario, silence):
    # Frames back (or the run over) before the 0.6 s limit with the fill valve still open: the
    # check cannot tell a late close from none, so it says so instead of passing 0.5-0.6 s.
    ch = virtual_channel()
    with misbehaving.IgnoresWatchdog(ch):
        result = run_bench(RunOptions(scenario=scenario, controller="external",
                                      bus=f"virtual:{ch}",
                                      faults=FaultSchedule((parse_fault(silence),))))
    m = result.check("safety.watchdog_close_s")
    assert m.outcome is not Outcome.PASS, m.summary()
