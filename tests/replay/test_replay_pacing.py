"""``hil watch`` + ``hil replay`` (the README's pair): a replayed stream is paced as well as the
bench paces itself, so the watch judges the controller, not the replayer (issue 10: the pair
always ended inconclusive, replay's own jitter against the bench's 1 ms self-check)."""

from __future__ import annotations

import can

from hil.checks import Outcome
from hil.observer import BusObserver
from hil.recorded import judge_record
from hil.replay import replay
from hil.runner.run import RunOptions, run_bench


def test_a_replayed_run_is_paced_within_the_bench_schedule_limit(tmp_path):
    out = tmp_path / "run"
    run_bench(RunOptions(scenario="paper-step", controller="ma", deadband_lbf=5.0,
                         duration_s=8.0, out_dir=out))
    channel = f"replay-pacing-{id(tmp_path)}"
    sender = can.Bus(interface="virtual", channel=channel)
    watcher = can.Bus(interface="virtual", channel=channel)
    observer = BusObserver(description="test")
    notifier = can.Notifier(watcher, [observer], timeout=0.05)
    try:
        stats = replay(out / "bus.blf", sender, realtime=True)
    finally:
        notifier.stop()
        sender.shutdown()
        watcher.shutdown()
    observer.finish()
    assert stats.sent > 100 and stats.failed == 0
    checks = {m.name: m for m in judge_record(observer.record(), has_true_force=False)}
    schedule = checks["timing.bench_schedule_error_p99_us"]
    # Judged by the bench's own 1 ms self-check, as hil watch judges it: the replayer spins
    # the last 2 ms like the bench (python-can's MessageSync, sleeping only: 4-29 ms in the
    # guest, 350 ms here under load).
    assert schedule.outcome is Outcome.PASS, schedule.summary()
    # The replayer says how well it kept the recorded spacing.
    assert stats.lateness_p99_us is not None and stats.lateness_p99_us < 1000.0
