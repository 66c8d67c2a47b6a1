"""``hil watch`` + ``hil replay`` (the README's pair): a replayed stream is paced as well as the
bench paces itself, so the watch judges the controller, not the replayer (issue 10: the pair
always ended inconclusive, replay's own jitter against the bench's 1 ms self-check)."""

from __future__ import annotations

import can
import pytest

from hil.checks import Outcome
from hil.observer import BusObserver
from hil.recorded import judge_record
from hil.replay import replay
from hil.runner.run import RunOptions, run_bench

#: Judged on the wall clock: make test's serial pass (docs/testing.md).
pytestmark = pytest.mark.wallclock


def _replay_and_watch(out, attempt: int):
    channel = f"replay-pacing-{id(out)}-{attempt}"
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
    return stats, {m.name: m for m in judge_record(observer.record(), has_true_force=False)}


def test_a_replayed_run_is_paced_within_the_bench_schedule_limit(tmp_path):
    out = tmp_path / "run"
    run_bench(RunOptions(scenario="paper-step", controller="ma", deadband_lbf=5.0,
                         duration_s=8.0, out_dir=out))
    # Wall clock on a shared machine: one host stall over 1 ms among the 80 frames fails an
    # attempt (the bench would call such a run inconclusive too), so up to three are made; the
    # old pacing (python-can's MessageSync, sleeping only) failed by 4-29 ms in the guest and
    # 350 ms here under load, every time.
    failures = []
    for attempt in range(3):
        stats, checks = _replay_and_watch(out, attempt)
        assert stats.sent > 100 and stats.failed == 0
        schedule = checks["timing.bench_schedule_error_p99_us"]
        # Judged by the bench's own 1 ms self-check, as hil watch judges it; and the replayer
        # says how well it kept the recorded spacing.
        if (schedule.outcome is Outcome.PASS and stats.lateness_p99_us is not None
                and stats.lateness_p99_us < 1000.0):
            return
        failures.append((schedule.summary(), stats.lateness_p99_us))
    raise AssertionError(f"replay paced worse than the bench's 1 ms self-check in 3 of 3 "
                         f"attempts: {failures}")
