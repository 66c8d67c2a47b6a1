"""Reply pairing on its own: what answers, what is late, what mismatches, what is unsolicited
or foreign, when a controller is stopped. The closed loop and the bus observer both judge
replies through this one object."""

from __future__ import annotations

import math

import can
import pytest

from hil.checks.builder import RecordBuilder
from hil.observer import BusObserver
from hil.protocol import LoadCell, Setpoint, ValveCmd, ValveMode, load_codec
from hil.runner.pairing import DEAD_AFTER_MISSED, DEAD_AFTER_S, REMEMBER_EXPIRED, ReplyPairing
from hil.trace import TraceRow

NAN = math.nan


def _row(t_s: float) -> TraceRow:
    return TraceRow(
        t_s=t_s, setpoint_lbf=30.0, deadband_lbf=1.25, force_true_lbf=30.0,
        force_measured_lbf=30.2, estimate_lbf=NAN, fill=False, vent=False, off_bottom=False,
        wet_weight_lbf=60.0, cylinder_air_kg=2.0, air_per_buoyancy_kg_per_lbf=0.00086,
        latency_s=NAN, schedule_error_s=0.0)


def _cmd(counter: int, mode: ValveMode = ValveMode.REGULATE, fill: bool = False) -> ValveCmd:
    return ValveCmd(fill=fill, vent=False, mode=mode, echo_counter=counter, estimate_lbf=29.9)


class _Bench:
    """A pairing as the loop uses it: missed rows collected, one LoadCell per sample."""

    def __init__(self, period_s: float = 0.1, **kwargs):
        self.period_s = period_s
        self.builder = RecordBuilder("fast", period_s, 2.0, 30.0)
        self.missed: list[TraceRow] = []
        kwargs.setdefault("dead_after_missed", DEAD_AFTER_MISSED)
        self.pairing = ReplyPairing(self.builder, self.missed.append, **kwargs)

    def send(self, k: int, late_s: float = 0.0) -> None:
        self.pairing.expire(k)
        row = _row(k * self.period_s)._replace(schedule_error_s=late_s)
        self.pairing.sent(k & 0xFF, row, sent_s=100.0 + k, k=k)


def test_a_reply_answers_its_frame_and_resets_the_misses():
    bench = _Bench()
    bench.send(0)
    bench.send(1)  # frame 0 expires unanswered
    assert [r.t_s for r in bench.missed] == [0.0]
    assert bench.pairing.consecutive_missed == 1
    row = bench.pairing.reply(_cmd(1, fill=True), 101.25)
    assert row == _row(0.1)._replace(estimate_lbf=29.9, fill=True, latency_s=0.25)
    assert bench.pairing.answered == 1 and bench.pairing.missed == 1
    assert bench.pairing.consecutive_missed == 0
    assert not bench.pairing.pending
    # The same counter again answers nothing: nobody waits for it any more, and it never
    # expired, so it is a counter mismatch.
    assert bench.pairing.reply(_cmd(1), 200.0) is None
    assert bench.pairing.counter_mismatches == bench.builder.counter_mismatches == 1
    assert bench.pairing.late_replies == 0


def test_a_reply_after_its_frame_expired_is_late_not_a_mismatch():
    bench = _Bench()
    bench.send(0)
    bench.send(1)
    assert bench.pairing.reply(_cmd(0), 200.0) is None
    assert bench.pairing.late_replies == 1
    assert bench.pairing.counter_mismatches == 0
    assert bench.pairing.missed == 1 and bench.pairing.answered == 0
    assert 1 in bench.pairing.pending  # the late reply does not answer the next frame


def test_late_replies_are_recognised_for_the_last_few_expired_counters_only():
    bench = _Bench(dead_after_missed=1000)
    for k in range(REMEMBER_EXPIRED + 2):
        bench.send(k)
    # Counters 0 .. REMEMBER_EXPIRED have expired; only the newest REMEMBER_EXPIRED are kept.
    assert bench.pairing.reply(_cmd(REMEMBER_EXPIRED), 200.0) is None
    assert bench.pairing.late_replies == 1
    assert bench.pairing.reply(_cmd(0), 200.0) is None
    assert bench.pairing.late_replies == 1 and bench.pairing.counter_mismatches == 1


def test_a_counter_nobody_sent_is_a_mismatch_but_a_watchdog_close_is_not():
    bench = _Bench()
    bench.send(0)
    assert bench.pairing.reply(_cmd(77), 200.0) is None
    assert bench.pairing.counter_mismatches == 1
    # A watchdog close echoes the last counter it saw, whatever it is: exempt.
    assert bench.pairing.reply(_cmd(78, ValveMode.WATCHDOG), 200.0) is None
    assert bench.pairing.counter_mismatches == 1 and bench.pairing.late_replies == 0
    assert 0 in bench.pairing.pending  # neither touched the frame that is waiting


def test_the_controller_is_stopped_after_the_consecutive_misses_once():
    bench = _Bench()
    bench.send(0)
    assert bench.pairing.reply(_cmd(0), 200.0) is not None  # answered once: not "never"
    for k in range(1, DEAD_AFTER_MISSED + 1):
        bench.send(k)
    assert bench.pairing.consecutive_missed == DEAD_AFTER_MISSED - 1
    assert not bench.pairing.dead and not bench.builder.controller_failures
    bench.send(DEAD_AFTER_MISSED + 1)  # the tenth consecutive miss
    assert bench.pairing.dead
    assert bench.builder.controller_failures == [(pytest.approx(DEAD_AFTER_MISSED * 0.1), (
        f"stopped answering: no ValveCmd for {DEAD_AFTER_MISSED} consecutive LoadCell frames "
        "(1 s)"))]
    for k in range(DEAD_AFTER_MISSED + 2, DEAD_AFTER_MISSED + 30):
        bench.send(k)
    assert len(bench.builder.controller_failures) == 1  # recorded once
    # An answer resets the count, as the bench's own rule does, but a stopped controller
    # stays stopped: the run records when it stopped, not a recovery.
    assert bench.pairing.reply(_cmd((DEAD_AFTER_MISSED + 29) & 0xFF), 200.0) is not None
    assert bench.pairing.consecutive_missed == 0 and bench.pairing.dead


def test_the_dead_rule_takes_the_callers_word_and_its_threshold():
    gone: list[str | None] = [None]
    bench = _Bench(dead_after_missed=3, gone=lambda: gone[0], seen_by=" (seen on the bus)")
    bench.send(0)
    bench.send(1)
    bench.send(2)
    assert not bench.pairing.dead
    bench.send(3)
    assert bench.builder.controller_failures == [(pytest.approx(0.2), (
        "stopped answering: no ValveCmd for 3 consecutive LoadCell frames (0.3 s) (seen on the "
        "bus)"))]

    early = _Bench(gone=lambda: gone[0])
    early.send(0)
    gone[0] = "exited with code 3"
    early.send(1)  # one miss, but the caller knows the process is gone
    assert early.pairing.dead
    assert early.builder.controller_failures == [(0.0, "exited with code 3")]


def test_a_controller_that_never_answered_goes_to_the_callers_verdict():
    said: list[str | None] = []

    def never_answered(gone: str | None) -> None:
        said.append(gone)
        raise RuntimeError("lock-step needs the reply contract")

    bench = _Bench(dead_after_missed=2, on_never_answered=never_answered)
    bench.send(0)
    bench.send(1)
    with pytest.raises(RuntimeError, match="reply contract"):
        bench.send(2)
    assert said == [None]
    assert not bench.builder.controller_failures


def test_stop_marks_the_controller_stopped_once_and_records_nothing():
    bench = _Bench()
    assert bench.pairing.stop() is True
    assert bench.pairing.stop() is False
    for k in range(DEAD_AFTER_MISSED + 5):
        bench.send(k)
    assert bench.pairing.dead and not bench.builder.controller_failures


def test_expire_all_finishes_every_pending_frame_oldest_first():
    bench = _Bench()
    for k in range(3):
        bench.pairing.sent(k, _row(k * 0.1), sent_s=float(k), k=k)
    bench.pairing.expire(None)
    assert [r.t_s for r in bench.missed] == pytest.approx([0.0, 0.1, 0.2])
    assert not bench.pairing.pending and bench.pairing.missed == 3


def test_a_watchdog_command_is_never_the_reply_and_with_a_valve_open_is_unsolicited():
    bench = _Bench()
    bench.send(0)
    # A close echoing the pending counter (the controller's last accepted): no reply.
    assert bench.pairing.reply(_cmd(0, ValveMode.WATCHDOG), 100.2) is None
    assert bench.pairing.watchdog_closes == 1 and 0 in bench.pairing.pending
    assert bench.builder.unsolicited_commands == {}
    # Fill open in a watchdog frame breaks the protocol, whatever it echoes.
    assert bench.pairing.reply(_cmd(0, ValveMode.WATCHDOG, fill=True), 100.3, event=4) is None
    assert bench.builder.unsolicited_commands == {"watchdog_with_a_valve_open": 1}
    assert bench.builder.unsolicited_events == [4]
    assert bench.pairing.counter_mismatches == 0
    # The real reply still answers.
    assert bench.pairing.reply(_cmd(0), 100.4) is not None
    # Answered again: unsolicited (and, as before, a counter mismatch).
    assert bench.pairing.reply(_cmd(0, fill=True), 100.5, event=5) is None
    assert bench.pairing.reply(_cmd(99), 100.6) is None
    assert bench.builder.unsolicited_commands == {
        "watchdog_with_a_valve_open": 1, "counter_already_answered": 1, "counter_not_awaited": 1}
    assert bench.builder.unsolicited_events == [4, 5]
    assert bench.pairing.counter_mismatches == 2
    record = bench.builder.build()
    assert record.unsolicited_commands == bench.builder.unsolicited_commands


def _loadcell(counter: int, t_s: float):
    msg = load_codec().encode(LoadCell(30.0, counter & 0xFF))
    return can.Message(arbitration_id=msg.arbitration_id, data=msg.data, is_extended_id=False,
                       timestamp=t_s)


def _observe(frames) -> dict:
    observer = BusObserver(clock="log")
    observer.on_message_received(load_codec().encode(Setpoint(30.0, 1.25)))
    for counter, t in frames:
        observer.on_message_received(_loadcell(counter, t))
    observer.finish()
    return observer.record().foreign_frames


def test_a_bystander_counts_loadcells_out_of_sequence_as_foreign():
    one = [(k, 0.1 * k) for k in range(30)]
    assert _observe(one) == {}
    # Frames lost on the way (a step of a few, on time) and a new run after a pause: one sender.
    lost = [(k, 0.1 * k) for k in range(30) if k not in (7, 8, 20)]
    assert _observe(lost) == {}
    restart = one + [(k, 4.0 + 0.1 * k) for k in range(30)]
    assert _observe(restart) == {}
    # A second sender between the first one's frames: each of its frames is foreign.
    both = sorted(one + [(k + 128, 0.1 * k + 0.03) for k in range(30)], key=lambda f: f[1])
    assert _observe(both) == {"LoadCell": 30}
    # The same frame twice is no sequence either.
    assert _observe(sorted([*one, (5, 0.51)], key=lambda f: f[1])) == {"LoadCell": 1}


def test_dead_is_a_time_not_a_count_at_any_rate():
    """Real time has no count rule: the controller is stopped once its misses in a row add up
    to DEAD_AFTER_S of sample windows: 10 frames at 10 Hz, 1000 at 1 kHz."""
    for rate_hz in (10, 100, 1000):
        bench = _Bench(period_s=1.0 / rate_hz, dead_after_missed=None)
        bench.send(0)
        assert bench.pairing.reply(_cmd(0), 100.0) is not None
        frames = round(DEAD_AFTER_S * rate_hz)
        for k in range(1, frames + 1):  # frames 1 .. frames-1 missed and judged
            bench.send(k)
        assert not bench.pairing.dead, rate_hz
        bench.send(frames + 1)  # the frames-th miss in a row: DEAD_AFTER_S of silence
        assert bench.pairing.dead, rate_hz
        (t_s, how), = bench.builder.controller_failures
        assert t_s == pytest.approx(frames / rate_hz)
        assert f"no ValveCmd for {frames} consecutive LoadCell frames (1 s)" in how


def test_ten_missed_replies_at_1khz_are_not_a_dead_controller():
    bench = _Bench(period_s=0.001, dead_after_missed=None)
    bench.send(0)
    bench.pairing.reply(_cmd(0), 100.0)
    for k in range(1, 60):  # 58 missed in a row: 58 ms, far below the watchdog
        bench.send(k)
    assert bench.pairing.consecutive_missed == 58
    assert not bench.pairing.dead and not bench.builder.controller_failures


def test_a_miss_in_a_window_the_bench_was_late_for_is_the_benchs():
    """A host stall: the bench sends frames 5..24 late (a burst after the stall). Their misses,
    and the miss of frame 4 whose window the late frame 5 closed, are the bench's: counted
    apart, not in the controller's run of misses, which they neither lengthen nor reset."""
    bench = _Bench(period_s=0.001, dead_after_missed=None, dead_after_s=0.005)
    bench.send(0)
    bench.pairing.reply(_cmd(0), 100.0)
    bench.send(1)
    bench.send(2)  # frame 1 missed: the controller's (both frames on time)
    bench.send(3)
    bench.send(4)
    for k in range(5, 25):
        bench.send(k, late_s=0.020 - (k - 5) * 0.001)  # the burst: each late by more than 0.1 ms
    bench.send(25)
    bench.pairing.finish()
    assert bench.pairing.missed == 25
    # Frames 1, 2, 3 (on time, their next frame on time) and 25 (the last): the controller's.
    assert bench.pairing.missed_while_bench_late == 21  # frames 4 .. 24
    assert bench.pairing.consecutive_missed == 4
    # Five of its own in a row would be dead at 5 ms; the 21 the bench was late for do not
    # count, so the controller is not.
    assert not bench.pairing.dead


def test_a_controller_silent_through_a_stall_is_still_dead():
    bench = _Bench(period_s=0.001, dead_after_missed=None)
    bench.send(0)
    bench.pairing.reply(_cmd(0), 100.0)
    for k in range(1, 1200):
        bench.send(k, late_s=0.05 if 300 <= k < 320 else 0.0)
    bench.pairing.finish()
    assert bench.pairing.missed_while_bench_late == 21
    assert bench.pairing.dead
    (t_s, _), = bench.builder.controller_failures
    # 1000 of its own misses: frames 1 .. 1021 less the 21 excused (299 .. 319), the 1000th at
    # frame 1021.
    assert t_s == pytest.approx(1.021)
