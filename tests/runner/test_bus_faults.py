"""Bus faults (hil.faults.bus) played on real python-can buses: the record shows each one (the
frame really dropped, delayed, duplicated, corrupted), the report counts it, and the check it
exercises fails on a controller that mishandles it and passes on the stub where handling is
possible."""

from __future__ import annotations

import can
import misbehaving
import numpy as np
import pytest

from hil.checks import Outcome
from hil.errors import ConfigError
from hil.faults import FaultSchedule, parse_fault
from hil.faults.bus import FaultBus
from hil.protocol import FrameError, LoadCell, ValveCmd, load_codec
from hil.runner.controller import virtual_channel
from hil.runner.run import RunOptions, run_bench

CODEC = load_codec()
LOADCELL = CODEC.frame_id(LoadCell)
VALVECMD = CODEC.frame_id(ValveCmd)
#: paper-step fills from 52.5 s to about 56.8 s: a window there finds the fill valve open.
FILLING_S = 53.0


def faults(*specs: str) -> FaultSchedule:
    return FaultSchedule(tuple(parse_fault(s) for s in specs))


def run(tmp_path, *specs, controller="kf", bus=None, **kw):
    options = dict(duration_s=60.0, out_dir=tmp_path / "run", bus_log="bus.asc",
                   faults=faults(*specs), controller=controller, bus=bus)
    options.update(kw)
    return run_bench(RunOptions(**options))


def wire(tmp_path, start_s, end_s, frame_id=LOADCELL, rx=False):
    """The bus log's frames on ``frame_id`` in [start_s, end_s)."""
    return [m for m in can.LogReader(str(tmp_path / "run" / "bus.asc"))
            if m.arbitration_id == frame_id and start_s <= m.timestamp < end_s - 1e-9
            and m.is_rx == rx]


def in_window(result, start_s, end_s):
    t = result.loop.record.t_s
    return (t >= start_s - 1e-9) & (t < end_s - 1e-9)


def test_a_run_without_bus_faults_talks_to_the_bus_itself():
    seen = []
    run_bench(RunOptions(duration_s=2.0), on_loop=lambda loop: seen.append(loop.bus))
    assert not isinstance(seen[0], FaultBus)


def test_silence_keeps_every_loadcell_off_the_wire_and_the_stub_closes_the_valves(tmp_path):
    result = run(tmp_path, f"bus.silence@{FILLING_S}+3")
    rec = result.loop.record
    window = in_window(result, FILLING_S, FILLING_S + 3)
    assert not rec.loadcell_sent_ok[window].any() and rec.loadcell_sent_ok[~window].all()
    assert wire(tmp_path, FILLING_S, FILLING_S + 3) == []
    assert len(wire(tmp_path, FILLING_S - 1, FILLING_S)) == 10  # Setpoints and the rest go
    assert result.report["bus"]["faults"] == {"bus.silence": 30}
    assert result.loop.watchdog_closes >= 1
    m = result.check("safety.watchdog_close_s")
    # The fill valve was open at the last valid LoadCell: the stub's watchdog closed it. The
    # figure is wall clock (0.51 s on a quiet machine); its 0.6 s limit is the proof's, in
    # test_watchdog_proof.py. Here, with a margin a loaded machine cannot eat: closed, by the
    # watchdog, in well under the 3.1 s a controller without one leaves the valve open.
    assert 0.45 < m.value < 1.0 and m.at_s == pytest.approx(FILLING_S - 0.1), m.summary()
    assert result.check("timing.missed_replies").outcome is Outcome.PASS


def test_a_controller_that_ignores_the_watchdog_fails_the_fail_safe_check(tmp_path):
    ch = virtual_channel()
    with misbehaving.IgnoresWatchdog(ch):
        result = run(tmp_path, f"bus.silence@{FILLING_S}+3", controller="external",
                     bus=f"virtual:{ch}")
    m = result.check("safety.watchdog_close_s")
    assert m.outcome is Outcome.FAIL
    # From the last valid LoadCell to the first it accepts after (it never tripped, so the
    # first frame after the silence is a skipped counter to it): the valve stayed open.
    assert m.value >= 3.1 and "never commanded closed" in m.detail


def test_drops_are_seeded_and_every_nth_is_exact(tmp_path):
    def lost(seed, spec):
        result = run(tmp_path / str(seed), spec, seed=seed, duration_s=20.0)
        sent = {CODEC.decode(m).counter for m in wire(tmp_path / str(seed), 5, 15)}
        return result, sorted(set(range(50, 150)) - {c + 0 for c in sent} - set())

    spec = "bus.drop@5+10:probability=0.3"
    a, lost_a = lost(1, spec)
    _, lost_b = lost(1, spec)
    assert lost_a == lost_b and 10 < len(lost_a) < 60  # the same seed drops the same frames
    assert a.report["bus"]["faults"]["bus.drop"] == len(lost_a)
    every, lost_every = lost(2, "bus.drop@5+10:every_n=4")
    assert every.report["bus"]["faults"]["bus.drop"] == 25 == len(lost_every)


def test_delay_shows_in_the_reply_latency(tmp_path):
    result = run(tmp_path, "bus.delay@10+5:delay_ms=80", duration_s=20.0)
    rec = result.loop.record
    window = in_window(result, 10, 15)
    assert np.nanmedian(rec.latency_s[window]) >= 0.08
    assert np.nanmedian(rec.latency_s[~window]) < 0.08
    assert result.report["bus"]["faults"] == {"bus.delay": 50}
    assert result.check("timing.response_latency_p99_ms").outcome is Outcome.FAIL


def test_duplicates_go_out_twice_and_a_credulous_controller_answers_both(tmp_path):
    result = run(tmp_path / "stub", "bus.duplicate@10+2", duration_s=20.0)
    counters = [CODEC.decode(m).counter for m in wire(tmp_path / "stub", 10, 12)]
    assert len(counters) == 40 and len(set(counters)) == 20
    assert result.report["bus"]["faults"] == {"bus.duplicate": 20}
    for name in ("bus.unsolicited_commands", "timing.missed_replies"):
        assert result.check(name).outcome is Outcome.PASS, result.summary()
    ch = virtual_channel()
    with misbehaving.Credulous(ch):
        bad = run(tmp_path / "bad", "bus.duplicate@10+2", duration_s=20.0,
                  controller="external", bus=f"virtual:{ch}")
    m = bad.check("bus.unsolicited_commands")
    assert m.outcome is Outcome.FAIL and m.extra.get("counter_already_answered", 0) >= 15


def test_reorder_swaps_frames_on_the_wire(tmp_path):
    result = run(tmp_path / "stub", "bus.reorder@10+2:every_n=5", duration_s=20.0)
    counters = [CODEC.decode(m).counter for m in wire(tmp_path / "stub", 9.95, 12.2)]
    assert counters != sorted(counters) and sorted(counters) == list(range(100, 122))
    assert result.report["bus"]["faults"] == {"bus.reorder": 4}
    # The stub rejects both frames of a swap and the next (it resynchronises on the older);
    # none is owed a reply, so it misses none and answers none it should not.
    for name in ("bus.unsolicited_commands", "timing.missed_replies"):
        assert result.check(name).outcome is Outcome.PASS, result.summary()
    assert (~result.loop.record.loadcell_sent_ok).sum() == 12
    ch = virtual_channel()
    with misbehaving.Credulous(ch):
        bad = run(tmp_path / "bad", "bus.reorder@10+2:every_n=5", duration_s=20.0,
                  controller="external", bus=f"virtual:{ch}")
    assert bad.check("bus.unsolicited_commands").outcome is Outcome.FAIL


@pytest.mark.parametrize("spec, why", [
    ("bus.bad_crc@{}+3", "crc"),
    ("bus.bad_dlc@{}+3:dlc_bytes=5", "length"),
])
def test_corrupted_frames_go_on_the_wire_corrupted(tmp_path, spec, why):
    spec = spec.format(FILLING_S)
    result = run(tmp_path / "stub", spec)
    frames = wire(tmp_path / "stub", FILLING_S, FILLING_S + 3)
    assert len(frames) == 30
    for m in frames:
        with pytest.raises(FrameError) as error:
            CODEC.decode(m)
        assert error.value.kind == why
    assert result.report["bus"]["faults"] == {spec.split("@")[0]: 30}
    m = result.check("safety.watchdog_close_s")
    assert 0.45 < m.value < 1.0 and result.loop.watchdog_closes >= 1, m.summary()
    ch = virtual_channel()
    with misbehaving.Credulous(ch):
        bad = run(tmp_path / "bad", spec, controller="external", bus=f"virtual:{ch}")
    assert bad.check("bus.unsolicited_commands").outcome is Outcome.FAIL


@pytest.mark.parametrize("spec", ["bus.counter_freeze@10+0.4", "bus.counter_skip@10+0.4"])
def test_counter_faults_change_the_counter_not_the_crc(tmp_path, spec):
    result = run(tmp_path / "stub", spec, duration_s=20.0)
    counters = [CODEC.decode(m).counter for m in wire(tmp_path / "stub", 10, 10.4)]
    if "freeze" in spec:
        assert counters == [100] * 4
    else:
        assert counters == [101 + 2 * i for i in range(4)]
    assert result.report["bus"]["faults"] == {spec.split("@")[0]: 3 if "freeze" in spec else 4}
    # Shorter than the watchdog: the stub rejects them without tripping, and is owed no reply.
    for name in ("bus.unsolicited_commands", "timing.missed_replies"):
        assert result.check(name).outcome is Outcome.PASS, result.summary()
    ch = virtual_channel()
    with misbehaving.Credulous(ch):
        bad = run(tmp_path / "bad", spec, duration_s=20.0, controller="external",
                  bus=f"virtual:{ch}")
    assert bad.check("bus.unsolicited_commands").outcome is Outcome.FAIL


def test_babble_floods_the_wire_deterministically_in_fast_mode(tmp_path):
    result = run(tmp_path, "bus.babble@5+2:rate_hz=500,frame_id=80", duration_s=10.0)
    assert result.report["bus"]["faults"] == {"bus.babble": 1000}
    assert len(wire(tmp_path, 0, 10, frame_id=80)) == 1000
    assert result.check("timing.missed_replies").outcome is Outcome.PASS


def test_lost_replies_are_missed_and_never_reach_the_bench(tmp_path):
    # Half a second: 10 lost in a row would be a controller that stopped answering.
    result = run(tmp_path, "bus.reply_drop@10+0.5", duration_s=20.0)
    # Five replies; a sixth if the 9.9 s reply was late enough to come in the window.
    assert result.report["bus"]["faults"]["bus.reply_drop"] in (5, 6)
    m = result.check("timing.missed_replies")
    assert m.outcome is Outcome.FAIL and m.value >= 5 and 9.85 < m.at_s < 10.05
    assert wire(tmp_path, 10, 10.5, frame_id=VALVECMD, rx=True) == []  # never reached it
    assert len(wire(tmp_path, 10.5, 11, frame_id=VALVECMD, rx=True)) == 5


def test_error_frames_are_refused_where_the_interface_cannot_send_them(tmp_path):
    with pytest.raises(ConfigError, match="real time"):
        run(tmp_path, "bus.error_frames@1+1")
    with pytest.raises(ConfigError, match="cannot be played on virtual"):
        run(tmp_path, "bus.error_frames@1+1", fast=False)
    assert not (tmp_path / "run").exists()  # found before a bus opened or a file was written


def test_a_faulted_run_judged_again_from_its_files_gives_the_same_fail_safe_figure(tmp_path):
    from hil.checks import evaluate
    from hil.recorded import load_run

    result = run(tmp_path, f"bus.bad_crc@{FILLING_S}+3")
    again = load_run(tmp_path / "run")
    assert np.array_equal(again.record.loadcell_sent_ok, result.loop.record.loadcell_sent_ok)
    m = {x.name: x for x in evaluate(again.record, again.limits)}["safety.watchdog_close_s"]
    assert m.value == pytest.approx(result.check("safety.watchdog_close_s").value)


@pytest.mark.wallclock
def test_in_real_time_the_babbler_is_a_node_of_its_own_and_delays_are_on_the_wire(tmp_path):
    result = run(tmp_path, "bus.babble@1+2:rate_hz=200,frame_id=80", "bus.delay@1+2:delay_ms=30",
                 duration_s=4.0, fast=False)
    counts = result.report["bus"]["faults"]
    # The babbler paces itself on absolute deadlines (it catches up after a stall): never more
    # than 400 frames in 2 s, and every one of them on the wire.
    assert counts["bus.babble"] <= 410
    assert len(wire(tmp_path, 0, 4, frame_id=80)) == counts["bus.babble"]
    assert counts["bus.delay"] == 20
    rec = result.loop.record
    window = in_window(result, 1, 3)
    assert np.nanmedian(rec.latency_s[window]) >= 0.03
    # Each delayed frame is logged at the run time it left, not the one it was due: at least
    # 30 ms after its sample's time (counter k is sample k, 0.1 s apart); a late host only
    # adds to that.
    sent = [m for m in wire(tmp_path, 0, 4) if 10 <= CODEC.decode(m).counter < 30]
    assert len(sent) == 20
    assert all(m.timestamp - CODEC.decode(m).counter * 0.1 >= 0.029 for m in sent), [
        (m.timestamp, CODEC.decode(m).counter) for m in sent]
    # Too few babble frames is the babbler's fault only if the host let the bench keep its own
    # schedule; a bench late beyond its self-check makes the run's wall-clock figures
    # unjudgeable (the run says so itself: inconclusive), so the count is not judged then.
    schedule = result.check("timing.bench_schedule_error_p99_us")
    if schedule.passed:
        assert counts["bus.babble"] >= 300, (counts, schedule.summary())
    elif counts["bus.babble"] < 300:
        pytest.skip(f"{counts['bus.babble']} babble frames in 2 s not judged: the bench was "
                    f"late itself ({schedule.summary()})")


class _StepClock:
    """A wall clock that moves only when slept on (the loop's Clock seam)."""

    def __init__(self):
        self.t = 1000.0
        self.slept: list[float] = []

    def now(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.slept.append(seconds)
        self.t += seconds

    def sleep_until(self, deadline: float, *, spin_s: float = 0.002) -> float:
        self.t = max(self.t, deadline)
        return self.t


@pytest.mark.parametrize("fast", [True, False])
def test_delays_are_timed_by_the_clock_seam_not_the_host_clock(fast):
    clock = _StepClock()
    channel = virtual_channel()
    inner = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    other = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    bus = FaultBus(inner, faults("bus.delay@0+100:delay_ms=5000"), CODEC, fast=fast,
                   clock=clock)
    try:
        msg = CODEC.encode(LoadCell(10.0, 1, False, False, True))
        msg.timestamp = 1.0
        bus.send(msg)
        if fast:
            # The 5 s delay passed on the seam's clock: on the host's it would take 5 s.
            assert clock.slept == [5.0]
            assert other.recv(1.0) is not None
        else:
            assert clock.slept == [] and other.recv(0.05) is None  # held until due
            clock.t += 4.9
            bus.recv(0.0)
            assert other.recv(0.05) is None
            clock.t += 0.2  # now past due on the seam's clock: released, whatever the host's
            bus.recv(0.0)
            assert other.recv(1.0) is not None
        assert bus.counts["bus.delay"] == 1
    finally:
        bus.shutdown()
        other.shutdown()
