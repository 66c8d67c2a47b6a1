"""A bus log keeps no send times of the bench's own, so a watchdog close in it that no silence
on the bus or fault explains cannot be told from a stall of the sender's host: the verdict is
not a pass (before this it read pass, the check "not judged")."""

from __future__ import annotations

import can

from hil.checks import Verdict
from hil.protocol import ValveCmd, ValveMode, load_codec
from hil.recorded import load_bus_log
from hil.runner.run import RunOptions, run_bench


def test_watchdog_closes_nothing_explains_in_a_bus_log_do_not_pass(tmp_path):
    run = tmp_path / "run"
    result = run_bench(RunOptions(controller="kf", deadband_lbf=2.5, duration_s=70, seed=1,
                                  out_dir=run))
    assert result.verdict is Verdict.PASS, result.summary()
    frames = list(can.LogReader(str(run / "bus.blf")))
    clean = load_bus_log(run / "bus.blf").judge()
    assert clean[1] is Verdict.PASS
    codec = load_codec()
    t0 = frames[0].timestamp
    for at_s in (20.05, 30.05, 40.05, 62.05):
        close = codec.encode(ValveCmd(False, False, ValveMode.WATCHDOG, 0, 30.0))
        close.timestamp = t0 + at_s
        close.is_rx = True
        frames.append(close)
    frames.sort(key=lambda m: m.timestamp)
    edited = tmp_path / "edited.blf"
    with can.Logger(str(edited)) as log:
        for msg in frames:
            log(msg)
    checks, outcome = load_bus_log(edited).judge()
    assert outcome is not Verdict.PASS
    unprompted = {m.name: m for m in checks}["controller.unprompted_watchdog_closes"]
    assert unprompted.unknown and "4 watchdog close(s)" in unprompted.detail
