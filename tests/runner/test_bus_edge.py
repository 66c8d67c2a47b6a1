"""The loop's and the watcher's bus edge: a bus log that says who sent each frame, on one channel;
one error is not a broken bus; a watcher that stopped receiving is never a pass.

(udp_multicast, with stray datagrams and looped-back frames, is in ``tests/bus``.)
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import can
import pytest

from hil.bus.health import BROKEN_AFTER_ERRORS, BROKEN_AFTER_S, SPIN_AFTER_S, ErrorStreak
from hil.checks import Verdict
from hil.runner.run import RunOptions, run_bench
from tests.judged import QUICK_STEP

BENCH_IDS = {0x080, 0x100}  # Setpoint, LoadCell
CONTROLLER_IDS = {0x101, 0x700}  # ValveCmd, ControllerStatus


@pytest.mark.parametrize(("bus_log", "channel"), [
    ("bus.blf", 0), ("bus.asc", 0), ("bus.log", "can0"),
])
def test_the_bus_log_says_who_sent_each_frame_on_one_channel(tmp_path, bus_log, channel):
    out = tmp_path / "run"
    # A step that judges the controller (record.longest_judged_hold_s), so the run can pass.
    result = run_bench(RunOptions(scenario=str(QUICK_STEP), controller="kf", deadband_lbf=2.5,
                                  out_dir=out, bus_log=bus_log))
    assert result.verdict is Verdict.PASS, result.summary()
    frames = list(can.LogReader(str(out / bus_log)))
    assert {m.arbitration_id for m in frames} == BENCH_IDS | CONTROLLER_IDS
    assert {m.is_rx for m in frames if m.arbitration_id in BENCH_IDS} == {False}
    assert {m.is_rx for m in frames if m.arbitration_id in CONTROLLER_IDS} == {True}
    # One bus, one channel: python-can's writers name it 1 in BLF and ASC (read back as 0) and
    # can0 in candump's format, so `canplayer vcan0=can0 -I bus.log` plays every frame. On
    # edf1828 the ValveCmds took the trailing digit of the virtual bus's name ("hil-PID-1").
    assert {m.channel for m in frames} == {channel}
    if bus_log == "bus.log":
        lines = (out / bus_log).read_text().splitlines()
        assert all(line.split()[1] == "can0" for line in lines)
        assert {line.split()[-1] for line in lines} == {"T", "R"}


def test_one_error_is_counted_and_not_a_broken_bus():
    streak = ErrorStreak()
    t = 0.0
    for _ in range(1000):  # a bad frame now and then, with good calls between them
        assert not streak.error(t)
        streak.ok()
        t += 0.001
    assert streak.errors == 1000 and streak.streak == 0


def test_errors_that_keep_coming_are_a_broken_bus():
    streak = ErrorStreak()
    t = 0.0
    broken_at = None
    while broken_at is None:
        if streak.error(t):
            broken_at = t
        t += 20e-6  # a dead pseudo-terminal raises every call, at once
    assert broken_at == pytest.approx(BROKEN_AFTER_S, abs=1e-4)
    # A burst of many errors in no time is not enough: they must last.
    burst = ErrorStreak()
    assert not any(burst.error(1e-6 * i) for i in range(10_000))
    # Nor are a few errors over a long time.
    few = ErrorStreak()
    assert not any(few.error(0.1 * i) for i in range(BROKEN_AFTER_ERRORS - 1))


def test_a_burst_of_bad_datagrams_is_read_on_without_rest_and_lasting_errors_are_not():
    """A receiver rests between tries only on errors that keep coming (``spinning``): a backlog
    of strays queued in the socket, read at once, must not delay the reply behind them (a rest
    after each put the first reply of a run 140 ms late, tests/bus/test_stray_datagrams.py)."""
    backlog = ErrorStreak()
    for i in range(50):
        backlog.error(1e-5 * i)  # 50 strays read in half a millisecond
    assert backlog.streak == 50 and not backlog.spinning
    dead = ErrorStreak()
    t = 0.0
    while not dead.spinning:
        dead.error(t)
        t += 20e-6
    assert SPIN_AFTER_S <= t < SPIN_AFTER_S + 1e-3


def test_errors_far_apart_are_separate_bad_frames_to_a_listener():
    # A Notifier's listener sees no clean waits: a quiet spell between errors stands for one.
    streak = ErrorStreak(quiet_s=0.02)
    assert not any(streak.error(0.05 * i) for i in range(100))  # a stray every 50 ms, 5 s
    assert any(streak.error(5.0 + 0.001 * i) for i in range(1000))  # a flood, 1 ms apart


def _slcan(msg: can.Message) -> bytes:
    return f"t{msg.arbitration_id:03X}{msg.dlc}{bytes(msg.data).hex().upper()}\r".encode()


@pytest.mark.wallclock
def test_a_watcher_whose_receiver_died_does_not_pass(tmp_path):
    # A passing run, played to `hil watch` over an slcan pseudo-terminal as an adapter would
    # report it, in real time; then the adapter goes away (the pty closes) and every read
    # fails. On edf1828 python-can's receive thread died on the first error, the watch froze
    # until --duration and then passed on what it had seen.
    recorded = tmp_path / "recorded"
    run_bench(RunOptions(controller="kf", deadband_lbf=2.5, duration_s=4, out_dir=recorded))
    frames = list(can.LogReader(str(recorded / "bus.blf")))
    frames.sort(key=lambda m: m.timestamp)
    master, slave = os.openpty()
    watch = subprocess.Popen(
        [sys.executable, "-m", "hil", "watch", "--bus", f"slcan:{os.ttyname(slave)}",
         "--duration", "30", "--no-dashboard"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert watch.stdout.readline().startswith("hil watch:")
        start = time.perf_counter()
        for msg in frames:
            delay = start + msg.timestamp - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            os.write(master, _slcan(msg))
        time.sleep(0.5)  # a closing pty discards what its other end has not read yet
        os.close(master)
        master = None
        closed = time.perf_counter()
        said, err = watch.communicate(timeout=20)
        ended_after_s = time.perf_counter() - closed
    finally:
        if master is not None:
            os.close(master)
        os.close(slave)
        if watch.poll() is None:
            watch.kill()
            watch.wait(timeout=10)
    assert "Traceback" not in err, err
    said = " ".join(said.split())
    assert "hil watch: the receiver stopped: the bus stayed broken" in said, said
    assert "Could not read from serial device" in said
    assert watch.returncode == 2, said  # inconclusive: never 0
    assert "verdict: inconclusive" in said
    assert ended_after_s < 15  # at once, not at --duration (30 s); typically under a second


@pytest.mark.wallclock
def test_a_replay_into_a_bus_that_stays_broken_stops_early(tmp_path):
    # The adapter goes away as the replay starts: every send fails from then on. Each failure
    # is counted, and the replay stops once they keep coming instead of playing the whole
    # 20 s log into nothing (on edf1828 it did, and its shutdown raised a traceback).
    recorded = tmp_path / "recorded"
    run_bench(RunOptions(controller="kf", deadband_lbf=2.5, duration_s=20, out_dir=recorded))
    master, slave = os.openpty()
    replay = subprocess.Popen(
        [sys.executable, "-m", "hil", "replay", str(recorded / "bus.blf"), "--bus",
         f"slcan:{os.ttyname(slave)}"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    try:
        assert replay.stdout.readline().startswith("hil replay:")
        os.close(master)
        master = None
        started = time.perf_counter()
        out, err = replay.communicate(timeout=60)
        took_s = time.perf_counter() - started
    finally:
        if master is not None:
            os.close(master)
        os.close(slave)
        if replay.poll() is None:
            replay.kill()
            replay.wait(timeout=10)
    said = " ".join(out.split())
    assert "Traceback" not in err, err
    assert replay.returncode == 1, said
    assert "hil replay: stopped early: the bus stayed broken" in said
    assert took_s < 15  # not the log's 20 s
