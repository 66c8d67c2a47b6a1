"""From the bus alone (``hil check LOG``), a hold lasts only while Setpoint frames keep coming:
one stopped for more than a few of its cycles, or in Mode HOLD, is no setpoint to judge a
controller against (:mod:`hil.observer`)."""

from __future__ import annotations

import dataclasses

import can
import pytest

from hil.checks import JUDGED_HOLD_CHECK, Verdict
from hil.observer import STALE_SETPOINT_CYCLES, observe_log
from hil.protocol import Setpoint, SetpointMode, load_codec
from hil.recorded import load
from hil.runner.run import RunOptions, run_bench


@pytest.fixture(scope="module")
def run_log(tmp_path_factory):
    """A 70 s paper-step run that passes (the step at 52.5 s judges it), and its bus log."""
    out = tmp_path_factory.mktemp("setpoint")
    result = run_bench(RunOptions(scenario="paper-step", duration_s=70.0, out_dir=out))
    assert result.verdict is Verdict.PASS
    return out / "bus.blf"


def _rewrite(src, dst, keep):
    """``src`` to ``dst``, each frame through ``keep(msg, setpoint_index)`` (None drops it)."""
    codec = load_codec()
    key = codec.frame_key(Setpoint)
    k = 0
    with can.LogReader(str(src)) as reader, can.Logger(str(dst)) as writer:
        for msg in reader:
            if (msg.arbitration_id, msg.is_extended_id) == key:
                msg = keep(msg, k, codec)
                k += 1
            if msg is not None:
                writer.on_message_received(msg)
    return dst


def test_the_whole_log_passes(run_log):
    _, outcome = load(run_log).judge()
    assert outcome is Verdict.PASS


def test_a_log_with_only_the_first_setpoint_is_not_a_pass(run_log, tmp_path):
    # On main at 87f5a55 this read pass: the first Setpoint (45 lbf) held for the whole log.
    log = _rewrite(run_log, tmp_path / "first.blf", lambda m, k, c: m if k == 0 else None)
    observer = observe_log(log)
    record = observer.record()
    cycle = load_codec().cycle_time_s(Setpoint)
    assert observer.without_setpoint > 0
    # The hold ends once the frames stop for more than a few cycles.
    assert not (record.t_s[~(record.setpoint_lbf == record.setpoint_lbf)]
                < STALE_SETPOINT_CYCLES * cycle).any()
    measurements, outcome = load(log).judge()
    assert outcome is Verdict.INCONCLUSIVE
    hold = {m.name: m for m in measurements}[JUDGED_HOLD_CHECK]
    assert not hold.passed and hold.value <= STALE_SETPOINT_CYCLES * cycle


def test_setpoints_in_mode_hold_are_no_hold_to_judge(run_log, tmp_path):
    def hold_mode(msg, k, codec):
        frame = codec.decode(msg)
        again = codec.encode(dataclasses.replace(frame, mode=SetpointMode.HOLD))
        again.timestamp = msg.timestamp
        return again

    log = _rewrite(run_log, tmp_path / "hold.blf", hold_mode)
    measurements, outcome = load(log).judge()
    assert outcome is Verdict.INCONCLUSIVE
    assert {m.name: m for m in measurements}[JUDGED_HOLD_CHECK].value == 0
