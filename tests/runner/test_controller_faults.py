"""Controller faults (hil.faults.controller) on the stub as a process (slcan over a pty): paused,
killed and reset mid-run at the run's time; refused, before a bus opens, where the bench cannot
signal the controller."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from hil.checks import Outcome
from hil.errors import ConfigError
from hil.faults import FaultSchedule, parse_fault
from hil.runner.run import RunOptions, run_bench


def _run(spec: str, **kw):
    options = dict(controller="kf", deadband_lbf=2.5, bus="slcan-pty", duration_s=10.0,
                   faults=FaultSchedule((parse_fault(spec),)))
    options.update(kw)
    return run_bench(RunOptions(**options))


@pytest.mark.parametrize("bus, controller, why", [
    (None, "kf", "runs inside the bench"),
    ("virtual:x", "kf", "runs inside the bench"),
    ("virtual:x", "external", "did not start an external controller"),
])
def test_controller_faults_are_refused_where_the_bench_cannot_signal_it(bus, controller, why,
                                                                       tmp_path):
    with pytest.raises(ConfigError, match=why):
        _run("controller.kill@1", bus=bus, controller=controller, out_dir=tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_pause_needs_real_time():
    with pytest.raises(ConfigError, match="real time"):
        _run("controller.pause@1+1")


@pytest.mark.slow
def test_a_killed_controller_is_a_failure_at_the_window(tmp_path):
    result = _run("controller.kill@4", duration_s=8.0)
    assert result.report["bus"]["faults"] == {"controller.kill": 1}
    m = result.check("controller.failures")
    assert m.outcome is Outcome.FAIL and "SIGKILL" in m.detail
    assert 4.0 <= m.at_s < 6.0


@pytest.mark.wallclock
@pytest.mark.slow
def test_a_paused_controller_misses_replies_and_answers_again_after(tmp_path):
    # Half a second: 10 missed in a row would be a controller that stopped answering.
    result = _run("controller.pause@4+0.5", fast=False)
    assert result.report["bus"]["faults"] == {"controller.pause": 1}
    rec = result.loop.record
    paused = (rec.t_s >= 4.05) & (rec.t_s < 4.5)
    assert np.isnan(rec.latency_s[paused]).all()  # a stopped process answers nothing
    # It was continued and answers again (on a loaded machine a real-time reply can come
    # late, so not every one is asked for).
    assert (~np.isnan(rec.latency_s[rec.t_s >= 6.0])).sum() >= 10
    assert result.check("timing.missed_replies").outcome is Outcome.FAIL
    assert result.check("controller.failures").outcome is Outcome.PASS


def test_restart_is_refused_on_slcan_pty():
    with pytest.raises(ConfigError, match="new pseudo-terminal"):
        _run("controller.restart@3", fast=False)


_IN_NETNS = """
import json, sys
import numpy as np
from hil.faults import FaultSchedule, parse_fault
from hil.runner.run import RunOptions, run_bench
r = run_bench(RunOptions(controller="kf", deadband_lbf=2.5, fast=False, duration_s=14.0,
                         bus="udp_multicast:239.74.163.9",
                         faults=FaultSchedule((parse_fault("controller.restart@3"),))))
rec = r.loop.record
answered = ~np.isnan(rec.latency_s)
print(json.dumps({"faults": r.report["bus"]["faults"],
                  "killed": int(answered[(rec.t_s >= 2.95) & (rec.t_s < 3.05)].sum()),
                  "after": int(answered[rec.t_s >= 10.0].sum())}))
"""


@pytest.mark.slow
@pytest.mark.netns
def test_a_restarted_controller_comes_back_fresh_over_udp_multicast(netns):
    done = subprocess.run(["ip", "netns", "exec", netns, sys.executable, "-c", _IN_NETNS],
                          capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stdout + done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["faults"] == {"controller.restart": 1}
    assert out["killed"] == 0  # killed before the 3.0 s frame left: nobody answers it
    # A new process came up on the same bus and answers (on a loaded machine a real-time
    # reply can come late, so not every one of the 40 is asked for).
    assert out["after"] >= 20
