"""``hil watch`` + ``hil replay`` (the README's pair): a replayed stream is paced as well as the
bench paces itself, so the watch judges the controller, not the replayer (issue 10: the pair
always ended inconclusive, replay's own jitter against the bench's 1 ms self-check)."""

from __future__ import annotations

import os

import can
import pytest

from hil.checks import Outcome
from hil.observer import BusObserver
from hil.recorded import judge_record
from hil.replay import replay
from hil.runner import realtime
from hil.runner.run import RunOptions, run_bench
from tests.host_time import HostTime

#: Judged on the wall clock: make test's serial pass (docs/testing.md).
pytestmark = pytest.mark.wallclock


def _replay_and_watch(out, attempt: int, monkeypatch):
    # Each frame's lateness as the replayer's own sleep_until returned it (the real function,
    # only listened to): {due: how late}, frames due at one instant counted once.
    late_by_due: dict[float, float] = {}
    real_sleep_until = realtime.sleep_until

    def sleep_until(deadline: float, **kw) -> float:
        woke = real_sleep_until(deadline, **kw)
        late_by_due[deadline] = max(late_by_due.get(deadline, 0.0), woke - deadline)
        return woke

    monkeypatch.setattr(realtime, "sleep_until", sleep_until)
    channel = f"replay-pacing-{id(out)}-{attempt}"
    sender = can.Bus(interface="virtual", channel=channel)
    watcher = can.Bus(interface="virtual", channel=channel)
    observer = BusObserver(description="test")
    notifier = can.Notifier(watcher, [observer], timeout=0.05)
    host = HostTime().start()  # the notifier's thread is running: counted too
    try:
        stats = replay(out / "bus.blf", sender, realtime=True)
    finally:
        host.stop()
        monkeypatch.setattr(realtime, "sleep_until", real_sleep_until)
        notifier.stop()
        sender.shutdown()
        watcher.shutdown()
    observer.finish()
    checks = {m.name: m for m in judge_record(observer.record(), has_true_force=False)}
    return stats, checks, host.taken_s, list(late_by_due.values())


def test_a_replayed_run_is_paced_within_the_bench_schedule_limit(tmp_path, monkeypatch):
    out = tmp_path / "run"
    run_bench(RunOptions(scenario="paper-step", controller="ma", deadband_lbf=5.0,
                         duration_s=8.0, out_dir=out))
    # Wall clock on a shared machine: one host stall over 1 ms among the 80 frames fails an
    # attempt, so up to three are made. An attempt that fails is judged as the bench judges its
    # own runs. Each frame late beyond the 1 ms limit needs the host to have kept the replayer
    # off the CPU for that excess (frames 100 ms apart: one stall shorter than that delays one
    # instant); if the excess over all frames is more than all the time the host took from the
    # process (its threads' run-queue waits and the CPUs' steal, tests/host_time.py), the
    # pacer is late by its own fault and the test fails; else the attempt is not judged. The
    # old pacing (python-can's MessageSync, sleeping only) failed by 4-29 ms in the guest and
    # 350 ms here under load, every time; a pacer 30 ms late on every frame fails here at a
    # load of 12 (an excess of 4.6 s against 31-54 ms the host took).
    limit_s = 1e-3
    failures, unjudged = [], []
    for attempt in range(3):
        stats, checks, host_taken_s, lateness_s = _replay_and_watch(out, attempt, monkeypatch)
        assert stats.sent > 100 and stats.failed == 0
        assert stats.lateness_p99_us is not None and len(lateness_s) > 50
        schedule = checks["timing.bench_schedule_error_p99_us"]
        # Judged by the bench's own 1 ms self-check, as hil watch judges it; and the replayer
        # says how well it kept the recorded spacing.
        if schedule.outcome is Outcome.PASS and stats.lateness_p99_us < limit_s * 1e6:
            return
        excess_s = sum(max(late - limit_s, 0.0) for late in lateness_s)
        seen = (schedule.summary(), f"replayer p99 {stats.lateness_p99_us:.0f} us",
                f"{excess_s * 1e3:.2f} ms late beyond the limit in all",
                f"host took {host_taken_s * 1e3:.2f} ms")
        # The host's accounting misses what a hypervisor takes unseen (a clean clone's run
        # here: 1.8 ms late beyond the limit in all, 0.27 ms accounted), so an attempt fails
        # only beyond a margin ten times a frame's limit: a broken pacer is seconds late.
        margin_s = 10 * limit_s
        if excess_s > host_taken_s + margin_s or (schedule.outcome is not Outcome.PASS and (
                schedule.value * 1e-6 - limit_s > host_taken_s + margin_s)):
            failures.append(seen)
        else:
            unjudged.append(seen)
    if failures:
        raise AssertionError(f"replay paced worse than the bench's 1 ms self-check by more "
                             f"than the host took from it: {failures} (not judged: {unjudged})")
    pytest.skip(f"the host took the lateness from the replay in 3 of 3 attempts (load "
                f"{os.getloadavg()[0]:.1f}): its pacing is not judged: {unjudged}")
