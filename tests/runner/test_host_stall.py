"""A host stall at 1 kHz is the bench's, never the controller's; a silent controller is dead
after a time, at any rate.

Deterministic: the loop runs in real-time mode on a clock of the test's own
(:class:`hil.runner.realtime.Clock`, the loop's one clock seam), which advances only when the
loop waits, and jumps once to inject a stall of the host at a chosen moment. The controller is
the firmware stub's own :class:`~firmware_stub.node.ControllerLogic` (the Kalman controller),
stepped behind a python-can ``BusABC`` that delivers its replies on that clock a fixed time
after each LoadCell: every frame goes through the real codec as bytes, and no real sleep races
the machine's load.
"""

from __future__ import annotations

import dataclasses
from collections import deque

import can
import numpy as np
import pytest

from firmware_stub.controllers import make_estimator
from firmware_stub.node import ControllerLogic
from hil.checks import Outcome, Verdict, evaluate, verdict
from hil.plant.model import PlantModel
from hil.plant.profile import load_plant_profile
from hil.protocol import load_codec
from hil.runner.loop import ClosedLoop, LoopOptions
from hil.runner.pairing import DEAD_AFTER_S
from hil.runner.realtime import Clock
from hil.scenarios import load_scenario
from hil.sensors.loadcell import LoadCell

REPLY_AFTER_S = 0.0001  # the controller's answer time: well inside a 1 ms period


class SteppedClock(Clock):
    """Time that passes only when the loop waits; ``stall_at_s`` (run time) makes it jump
    ``stall_s`` once, as if the host had not run the bench for that long."""

    def __init__(self, stall_at_s: float | None = None, stall_s: float = 0.0):
        self.t = 1000.0
        self.start = self.t
        self._stall = None if stall_at_s is None else (self.t + stall_at_s, stall_s)

    def now(self) -> float:
        return self.t

    def advance_to(self, t: float) -> None:
        self.t = max(self.t, t)
        if self._stall is not None and self.t >= self._stall[0]:
            self.t += self._stall[1]
            self._stall = None

    def sleep(self, seconds: float) -> None:
        self.advance_to(self.t + max(seconds, 0.0))

    def sleep_until(self, deadline: float, *, spin_s: float = 0.002) -> float:
        self.advance_to(deadline)
        return self.t


class SteppedStub(can.BusABC):
    """The stub's controller logic on the test's clock: each frame the bench sends is handed to
    it at once; what it answers arrives ``REPLY_AFTER_S`` later. ``silent_from_s`` (run time):
    from then on it answers nothing (a hung controller)."""

    def __init__(self, clock: SteppedClock, silent_from_s: float | None = None):
        super().__init__(channel="stepped")
        self.clock = clock
        self.silent_from = None if silent_from_s is None else clock.start + silent_from_s
        self.logic = ControllerLogic(make_estimator("kf", dt_s=0.001), deadband_lbf=1.25,
                                     now=clock.t)
        self.queue: deque[tuple[float, can.Message]] = deque()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        now = self.clock.t
        if self.silent_from is not None and now >= self.silent_from:
            return
        copy = can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                           is_extended_id=msg.is_extended_id)
        for reply in self.logic.on_message(copy, now):
            self.queue.append((now + REPLY_AFTER_S, reply))

    def recv(self, timeout: float | None = None) -> can.Message | None:
        # BusABC.recv's own loop counts its timeout on the real clock: this bus waits on the
        # test's.
        clock = self.clock
        if self.queue and self.queue[0][0] <= clock.t:
            return self.queue.popleft()[1]
        due = self.queue[0][0] if self.queue else float("inf")
        if timeout is not None and due > clock.t + timeout:
            clock.advance_to(clock.t + timeout)
            return None
        clock.advance_to(due)
        return self.queue.popleft()[1]

    def _recv_internal(self, timeout: float | None):
        raise NotImplementedError("recv is this bus's own")

    def shutdown(self) -> None:
        super().shutdown()


def run_1khz(duration_s: float, *, rate_hz: float = 1000.0, **clock_and_stub):
    """A real-time run of ``paper-step`` at ``rate_hz`` on the stepped clock; the verdict and
    the checks by name."""
    stall = {k: clock_and_stub.pop(k) for k in ("stall_at_s", "stall_s") if k in clock_and_stub}
    clock = SteppedClock(**stall)
    return _run(clock, SteppedStub(clock, **clock_and_stub), duration_s, rate_hz)


def _run(clock: SteppedClock, bus: SteppedStub, duration_s: float, rate_hz: float):
    """``bus``'s controller against ``paper-step`` at ``rate_hz`` in real time on ``clock``."""
    scenario = dataclasses.replace(load_scenario("paper-step"), duration_s=duration_s)
    base = load_plant_profile(scenario.plant)
    profile = dataclasses.replace(
        base, loadcell=dataclasses.replace(base.loadcell, sample_rate_hz=rate_hz))
    loop = ClosedLoop(scenario, PlantModel(profile, scenario.disturbances),
                      LoadCell(profile.loadcell, np.random.default_rng(0)), bus, load_codec(),
                      deadband_lbf=1.25, options=LoopOptions(fast=False), clock=clock)
    try:
        result = loop.run()
    finally:
        bus.shutdown()
    measurements = evaluate(result.record)
    return verdict(measurements), {m.name: m for m in measurements}, result


def test_a_clean_1khz_run_on_the_stepped_clock_passes_its_timing_checks():
    _outcome, checks, result = run_1khz(3.0)
    assert result.record.samples == 3000
    for name in ("timing.missed_replies", "timing.missed_while_bench_late",
                 "controller.failures", "timing.bench_schedule_error_p99_us"):
        assert checks[name].passed, checks[name].summary()
    assert checks["timing.missed_replies"].value == 0


def test_a_host_stall_at_1khz_makes_the_run_inconclusive_not_the_controllers_failure():
    """A 15 ms stall: the bench wakes 15 frames behind and sends them in a burst, reading no
    reply in between (their windows are gone). Today's rule took 10 such misses for a dead
    controller and failed the run; 15 late frames in 5000 leave the schedule's p99 alone."""
    outcome, checks, _result = run_1khz(5.0, stall_at_s=2.0005, stall_s=0.015)
    missed, late = checks["timing.missed_replies"], checks["timing.missed_while_bench_late"]
    assert late.value >= 10, late.summary()  # the bench's misses: reported
    assert missed.value == 0, missed.summary()  # and not counted against the controller
    assert checks["controller.failures"].value == 0, checks["controller.failures"].summary()
    assert checks["timing.bench_schedule_error_p99_us"].passed  # the p99 cannot see it
    assert not late.passed
    assert outcome is Verdict.INCONCLUSIVE
    assert late.at_s == pytest.approx(2.0, abs=0.002)


@pytest.mark.parametrize("rate_hz", [10.0, 100.0, 1000.0])
def test_a_controller_silent_for_longer_than_the_watchdog_is_dead_at_any_rate(rate_hz):
    outcome, _checks, result = run_1khz(2.5, rate_hz=rate_hz, silent_from_s=0.5)
    failures = result.record.controller_failures
    assert len(failures) == 1
    t_s, how = failures[0]
    # The first unanswered frame is the one sent at 0.5 s; DEAD_AFTER_S of them later, dead.
    assert t_s == pytest.approx(0.5 + DEAD_AFTER_S - 1 / rate_hz, abs=1.5 / rate_hz)
    assert "stopped answering" in how
    assert outcome is Verdict.FAIL


def test_a_short_silence_at_1khz_is_missed_replies_not_a_dead_controller():
    """50 ms without replies (50 frames at 1 kHz, a tenth of the watchdog): the controller
    missed replies, which fail the run, but it did not die."""
    outcome, checks, _result = _short_silence(1.0, 0.05)
    assert checks["controller.failures"].value == 0, checks["controller.failures"].summary()
    assert 45 <= checks["timing.missed_replies"].value <= 55
    assert outcome is Verdict.FAIL


class _ComesBack(SteppedStub):
    def __init__(self, clock, silent_from_s: float, silent_for_s: float):
        super().__init__(clock, silent_from_s=silent_from_s)
        self.back_at = clock.start + silent_from_s + silent_for_s

    def send(self, msg, timeout=None):
        if self.clock.t >= self.back_at:
            self.silent_from = None
        super().send(msg, timeout)


def _short_silence(from_s: float, for_s: float):
    clock = SteppedClock()
    return _run(clock, _ComesBack(clock, from_s, for_s), 3.0, 1000.0)


def test_a_dead_controller_stays_failed_when_the_bench_is_late_once_after():
    # Its own misses and its death leave the bench's windows out already: one late window
    # half a second after it died must not turn its failure into "inconclusive".
    outcome, checks, _result = run_1khz(2.5, silent_from_s=0.5, stall_at_s=2.0005,
                                        stall_s=0.015)
    assert checks["timing.missed_while_bench_late"].outcome is Outcome.FAIL
    assert checks["controller.failures"].outcome is Outcome.FAIL
    assert outcome is Verdict.FAIL
