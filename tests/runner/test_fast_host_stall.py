"""A host stall in a fast (lock-step) run is the bench's, and a watchdog close with nothing to
close for is the controller's: neither reads as a pass.

A fast run's sample clock is simulated, but a controller's watchdog runs on the wall clock: a
stall of the host between two LoadCells is a silence the stub closes its valves for, which
changes the run while the schedule check (0 on the simulated clock) sees nothing. Deterministic:
the loop and the stub's lock-step link share a clock of the test's own, which moves a little on
every reading and jumps once, at a chosen reading, as a stalled host would.
"""

from __future__ import annotations

import dataclasses
import json

import can
import numpy as np
import pytest

from firmware_stub.controllers import make_estimator
from firmware_stub.node import ControllerLogic
from hil.bus.lockstep import LockstepBus
from hil.checks import Outcome, Verdict, evaluate, verdict
from hil.cli import main as hil_main
from hil.plant.model import PlantModel
from hil.plant.profile import load_plant_profile
from hil.protocol import LoadCell as LoadCellFrame
from hil.protocol import load_codec
from hil.runner.loop import ClosedLoop, LoopOptions
from hil.runner.realtime import Clock
from hil.runner.run import RunOptions, run_bench
from hil.scenarios import load_scenario
from hil.sensors.loadcell import LoadCell
from tests.judged import QUICK_STEP

CODEC = load_codec()
TICK_S = 2e-6  # what one reading of the clock costs, so that time passes on a busy loop


class TickingClock(Clock):
    """Wall time that advances ``TICK_S`` per reading and by what is slept; at reading number
    ``stall_at`` it jumps ``stall_s`` once."""

    def __init__(self, stall_at: int | None = None, stall_s: float = 0.0):
        self.t = 500.0
        self.reads = 0
        self._stall = (stall_at, stall_s)

    def now(self) -> float:
        self.reads += 1
        self.t += TICK_S
        if self.reads == self._stall[0]:
            self.t += self._stall[1]
        return self.t

    def sleep(self, seconds: float) -> None:
        self.t += max(seconds, 0.0)

    def sleep_until(self, deadline: float, *, spin_s: float = 0.002) -> float:
        self.t = max(self.t, deadline)
        return self.t


class EagerWatchdog:
    """The stub's logic, except that at LoadCell counter ``at_counter`` its watchdog closes as if
    its own clock had jumped a second: a controller whose watchdog trips with LoadCells on time."""

    def __init__(self, logic: ControllerLogic, at_counter: int):
        self.logic, self.at_counter = logic, at_counter

    def on_message(self, msg: can.Message, now: float) -> list[can.Message]:
        out = []
        frame = CODEC.decode(msg)
        if isinstance(frame, LoadCellFrame) and frame.counter == self.at_counter:
            out += self.logic.on_tick(now + 1.0)
        return out + self.logic.on_message(msg, now)

    def on_tick(self, now: float) -> list[can.Message]:
        return self.logic.on_tick(now)

    def next_deadline(self) -> float:
        return self.logic.next_deadline()


def fast_run(clock: TickingClock, duration_s: float = 30.0, eager_at: int | None = None):
    """A fast run of ``tests/quick-step.toml`` against the Kalman stub over the lock-step link,
    both on ``clock``: the verdict, the checks by name, the loop's result."""
    # A step that judges the controller (record.longest_judged_hold_s), so the run can pass.
    scenario = dataclasses.replace(load_scenario(QUICK_STEP), duration_s=duration_s)
    profile = load_plant_profile(scenario.plant)
    bus = LockstepBus(clock=clock.now, sleep=clock.sleep)
    logic = ControllerLogic(make_estimator("kf", dt_s=0.1), deadband_lbf=1.25, codec=CODEC,
                            now=clock.now())
    bus.connect(logic if eager_at is None else EagerWatchdog(logic, eager_at))
    loop = ClosedLoop(scenario, PlantModel(profile, scenario.disturbances),
                      LoadCell(profile.loadcell, np.random.default_rng(0)), bus, CODEC,
                      deadband_lbf=1.25, options=LoopOptions(fast=True), clock=clock)
    try:
        result = loop.run()
    finally:
        bus.shutdown()
    measurements = evaluate(result.record)
    return verdict(measurements), {m.name: m for m in measurements}, result


def test_a_clean_fast_run_on_the_ticking_clock_passes_with_no_watchdog_close():
    outcome, checks, result = fast_run(TickingClock())
    assert outcome is Verdict.PASS
    assert result.watchdog_closes == 0
    assert checks["timing.loadcell_gap_max_s"].outcome is Outcome.PASS
    assert checks["timing.loadcell_gap_max_s"].value < 0.01
    assert checks["controller.unprompted_watchdog_closes"].value == 0


def test_a_host_stall_in_a_fast_run_that_trips_the_stubs_watchdog_is_inconclusive():
    # Reading 1000 of the clock (of some 2300) is some way into the run, between two LoadCells
    # or inside one send: wherever it lands, the stub sees 0.6 s without a LoadCell, over its
    # 0.5 s watchdog.
    outcome, checks, result = fast_run(TickingClock(stall_at=1_000, stall_s=0.6))
    assert result.watchdog_closes == 1  # the stall changed the run: the stub closed its valves
    gap = checks["timing.loadcell_gap_max_s"]
    assert gap.outcome is Outcome.FAIL and gap.value >= 0.6
    # The close is the bench's stall, not the controller's fault.
    assert checks["controller.unprompted_watchdog_closes"].value == 0
    assert outcome is Verdict.INCONCLUSIVE


def test_a_stall_under_the_watchdog_leaves_the_run_as_it_was():
    outcome, checks, result = fast_run(TickingClock(stall_at=1_000, stall_s=0.2))
    assert result.watchdog_closes == 0
    assert checks["timing.loadcell_gap_max_s"].outcome is Outcome.PASS
    assert 0.2 <= checks["timing.loadcell_gap_max_s"].value < 0.3
    assert outcome is Verdict.PASS


def test_a_watchdog_close_with_loadcells_on_time_is_the_controllers_failure():
    outcome, checks, result = fast_run(TickingClock(), eager_at=120)
    assert result.watchdog_closes == 1
    assert checks["timing.loadcell_gap_max_s"].outcome is Outcome.PASS
    unprompted = checks["controller.unprompted_watchdog_closes"]
    assert unprompted.outcome is Outcome.FAIL and unprompted.value == 1
    assert unprompted.at_s == pytest.approx(12.0, abs=0.3)
    assert outcome is Verdict.FAIL


def test_a_watchdog_close_inside_a_fault_is_prompted():
    record = fast_run(TickingClock(), eager_at=120)[2].record
    from hil.faults import FaultWindow

    record.faults = (FaultWindow("bus.silence", 11.0, 11.5),)
    checks = {m.name: m for m in evaluate(record)}
    assert checks["controller.unprompted_watchdog_closes"].value == 0


@pytest.mark.parametrize("gap_s", [0.7, None])
def test_hil_check_judges_the_recorded_gap_and_watchdog_closes_again(tmp_path, capsys, gap_s):
    """What report.json keeps of them is what `hil check` judges a run folder by."""
    out = tmp_path / "run"
    # A step that judges the controller, so the run can pass; this is about the gap and the
    # closes.
    result = run_bench(RunOptions(scenario=str(QUICK_STEP), out_dir=out))
    assert result.verdict is Verdict.PASS
    report = json.loads((out / "report.json").read_text())
    assert report["record"]["watchdog_close_t_s"] == []
    assert report["record"]["loadcell_gap"]["max_s"] < 0.4
    if gap_s is None:  # a report written before closes were kept: not known, never none
        del report["record"]["watchdog_close_t_s"], report["record"]["loadcell_gap"]
    else:
        report["record"]["loadcell_gap"] = {"max_s": gap_s, "at_s": 2.0, "long": [[2.0, gap_s]]}
    (out / "report.json").write_text(json.dumps(report))
    code = hil_main(["check", str(out)])
    text = capsys.readouterr().out
    if gap_s is None:
        assert code == 0
        assert "not measured" in text and "not known" in text
    else:
        assert code == 2, text
        assert "timing.loadcell_gap_max_s" in text


def test_fast_refuses_a_bus_delay_its_watchdog_would_take_for_a_silence(capsys, tmp_path):
    """--fast waits out a delay before each frame: over half the watchdog, the stub would see a
    silence before every frame, which no delayed bus gives, so the run is refused up front."""
    code = hil_main(["run", "--fault", "bus.delay@5+2:delay_ms=600", "--duration", "10",
                     "--no-dashboard", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code == 3
    assert "bus.delay@5+2:delay_ms=600" in err and "drop --fast" in err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("kind", ["sensor.offset", "valve.slow", "chamber.leak", "bus.delay",
                                  "bus.duplicate"])
def test_a_fault_that_cannot_starve_the_controller_explains_no_close(kind):
    """Only a fault that can keep LoadCells from the controller excuses its watchdog."""
    from hil.faults import FaultWindow

    record = fast_run(TickingClock(), eager_at=120)[2].record
    record.faults = (FaultWindow(kind, 11.0, 11.5),)
    checks = {m.name: m for m in evaluate(record)}
    assert checks["controller.unprompted_watchdog_closes"].value == 1
    assert verdict(list(checks.values())) is Verdict.FAIL


def test_a_stall_that_stretches_a_short_silence_past_the_watchdog_is_a_gap():
    """Samples a fault kept off the wire for less than the watchdog: the wall-clock time
    across them is a gap, so a stall there is the bench's, not a silence the run meant."""
    from hil.checks.builder import RecordBuilder

    builder = RecordBuilder("fast", 0.1, 1.0, 10.0)
    builder.loadcell_sent(10, 1.0, 100.0)
    builder.loadcell_sent(14, 1.4, 100.65)  # 0.3 s meant off the wire, 0.65 s on the clock
    assert builder.loadcell_gap_max_s == pytest.approx(0.65)
    builder.loadcell_sent(30, 3.0, 100.66)  # 1.6 s meant: a silence the run asked for
    assert builder.loadcell_gap_max_s == pytest.approx(0.65) and len(builder.loadcell_gaps) == 1


def test_a_stall_inside_the_last_send_is_a_gap():
    """Reading some 2300 is in the last sample's send: no next frame shows it, the run's end
    does, and the stub's close there is the stall's (inconclusive), not the controller's."""
    clean = TickingClock()
    fast_run(clean)
    outcome, checks, _ = fast_run(TickingClock(stall_at=clean.reads - 4, stall_s=0.6))
    assert checks["timing.loadcell_gap_max_s"].outcome is Outcome.FAIL
    assert checks["controller.unprompted_watchdog_closes"].value == 0
    assert outcome is Verdict.INCONCLUSIVE


def test_a_close_at_a_gap_under_the_limit_is_still_the_stalls():
    """A bench gap of half the watchdog or more with a watchdog close at it: the controller's own
    scheduling on top may have made it a trip, so the run is inconclusive, never the
    controller's failure and never a pass."""
    record = fast_run(TickingClock(), eager_at=120)[2].record
    record.loadcell_gaps = ((12.0, 0.3),)
    record.loadcell_gap_max_s, record.loadcell_gap_at_s = 0.3, 12.0
    checks = {m.name: m for m in evaluate(record)}
    assert checks["timing.loadcell_gap_max_s"].outcome is Outcome.FAIL
    assert checks["controller.unprompted_watchdog_closes"].value == 0
    assert verdict(list(checks.values())) is Verdict.INCONCLUSIVE


def test_a_bystanders_record_does_not_blame_a_close_on_the_controller():
    record = fast_run(TickingClock(), eager_at=120)[2].record
    record.loadcell_gap_max_s = float("nan")
    record.loadcell_gaps = ()
    check = {m.name: m for m in evaluate(record)}["controller.unprompted_watchdog_closes"]
    assert not check.judged and "bystander" in check.detail


def test_fast_adds_up_overlapping_delays(capsys, tmp_path):
    code = hil_main(["run", "--fault", "bus.delay@5+2:delay_ms=60", "--fault",
                     "bus.delay@6+2:delay_ms=60", "--duration", "10", "--no-dashboard",
                     "--out", str(tmp_path / "run")])
    assert code == 3 and "overlapping" in capsys.readouterr().err


def test_a_delay_too_short_for_a_watchdog_explains_no_close():
    from hil.faults import FaultWindow

    record = fast_run(TickingClock(), eager_at=120)[2].record
    record.faults = (FaultWindow("bus.delay", 11.0, 13.0, {"delay_ms": 1.0}),)
    assert {m.name: m for m in evaluate(record)}[
        "controller.unprompted_watchdog_closes"].value == 1


def test_closes_after_the_noted_gaps_ran_out_are_the_stalls():
    """The list of long gaps is bounded: a close after it is full may be at an unnoted stall,
    so it is the bench's (inconclusive), never the controller's."""
    from hil.checks.builder import GAP_NOTES_MAX

    record = fast_run(TickingClock(), eager_at=120)[2].record
    record.loadcell_gaps = tuple((0.001 * i, 0.3) for i in range(GAP_NOTES_MAX))
    record.loadcell_gap_max_s, record.loadcell_gap_at_s = 0.3, 0.0
    checks = {m.name: m for m in evaluate(record)}
    assert checks["controller.unprompted_watchdog_closes"].value == 0
    assert checks["timing.loadcell_gap_max_s"].outcome is Outcome.FAIL
