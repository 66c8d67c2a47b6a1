"""The lock-step link: the stub stepped in the bench's thread gives the threaded run, byte for byte.

The fast path (``--link lockstep``, the default of ``--fast`` with no ``--bus``) must not be a
second bench: for the same seeds and scenarios its trace.csv, its checks and its bus log are the
ones of the stub on a thread over python-can's virtual bus, apart from what is wall clock (the
reply latency). Then the bus itself: the stub's timers on the wall clock, filters, errors.
"""

from __future__ import annotations

import csv
import json

import can
import pytest

from firmware_stub.controllers import make_estimator
from firmware_stub.node import ControllerLogic
from hil.bus import hears_own_frames
from hil.bus.lockstep import LockstepBus
from hil.errors import ConfigError
from hil.protocol import ControllerStatus, LoadCell, Setpoint, SetpointMode, ValveCmd, load_codec
from hil.protocol.frames import ValveMode
from hil.runner.run import RunOptions, run_bench, stalled
from hil.study.engine import WALL_CLOCK_CHECKS

CODEC = load_codec()

CASES = [
    pytest.param("paper-step", "kf", 1.25, 0, None, id="paper-kf-1.25-s0"),
    pytest.param("paper-step", "kf", 5.0, 11, None, id="paper-kf-5-s11"),
    pytest.param("paper-step", "ma", 1.25, 2, None, id="paper-ma-1.25-s2"),
    pytest.param("paper-step", "ma", 5.0, 23, None, id="paper-ma-5-s23"),
    pytest.param("payload-change", "kf", None, 4, None, id="payload-kf-s4"),
    pytest.param("seafloor", "ma", None, 5, None, id="seafloor-ma-s5"),
    pytest.param("long-mission", "kf", None, 6, 600.0, id="long-mission-kf-600s-s6"),
]


def _trace(path):
    with path.open(newline="") as handle:
        rows = list(csv.reader(handle))
    wall = rows[0].index("latency_s")
    # Masked, not dropped: a reply that never came (NaN) must still match.
    return [[("nan" if v.lower() == "nan" else "wall") if i == wall and n else v
             for i, v in enumerate(row)] for n, row in enumerate(rows)]


def _frames(path):
    return [(m.timestamp, m.arbitration_id, bytes(m.data), m.dlc, m.is_rx, m.channel,
             m.is_extended_id, m.is_remote_frame, m.is_error_frame, m.is_fd)
            for m in can.LogReader(str(path))]


def _checks(report):
    out = []
    for check in report["checks"]:
        check = dict(check)
        if check["name"] in WALL_CLOCK_CHECKS:
            check["value"] = check["at_s"] = "wall"
        out.append(check)
    return out


#: Runs of a case, at most: the stub's heartbeat and watchdog run on the wall clock on both
#: links (as on a real bus), so a host that stalls a run for over 0.5 s (a shared CI machine
#: does) makes that one run trip the watchdog. Such a run says so (a watchdog close, a
#: LoadCell gap over its limit) and only then is tried again; any other difference fails at
#: once, since a real difference of the links is the same in every run of the same seed.
ATTEMPTS = 3


def _stalled(result) -> bool:
    """The host stalled the run (:func:`hil.runner.run.stalled`: a LoadCell gap over its
    limit), or it starved the stub's thread: the stub's watchdog closed with no such gap, which
    its own wall clock saw and the bench's did not."""
    return stalled(result) or result.loop.watchdog_closes > 0


def _differences(tmp_path, scenario, controller, deadband, seed, duration):
    """What differs between the two links' runs of one case, and whether a stall explains it."""
    runs = {}
    for link in ("thread", "lockstep"):
        runs[link] = run_bench(RunOptions(
            scenario=scenario, controller=controller, deadband_lbf=deadband, seed=seed,
            duration_s=duration, link=link, out_dir=tmp_path / link))
    thread, lockstep = runs["thread"], runs["lockstep"]
    assert thread.report["bus"]["spec"].startswith("virtual:")
    assert lockstep.report["bus"]["spec"].startswith("lockstep:hil-")
    on_disk = {link: json.loads((tmp_path / link / "report.json").read_text())
               for link in runs}
    frames = {link: _frames(tmp_path / link / "bus.blf") for link in runs}
    # Both directions are there, on the log's one channel: the comparison compares something.
    assert {f[4] for f in frames["lockstep"]} == {True, False}
    assert {f[5] for f in frames["lockstep"]} == {0}
    assert len(frames["thread"]) == thread.loop.frames_sent + thread.loop.frames_received
    differ = []
    for what, a, b in (
        ("verdict", thread.verdict, lockstep.verdict),
        # The spec, the link and how python-can opened the bus (interface, channel) say which
        # link ran; everything else the bus section counts must be the same.
        ("report bus", {**thread.report["bus"], "opened": None},
         {**lockstep.report["bus"], "spec": thread.report["bus"]["spec"], "link": "thread",
          "opened": None}),
        ("checks", _checks(thread.report), _checks(lockstep.report)),
        ("report.json checks", _checks(on_disk["thread"]), _checks(on_disk["lockstep"])),
        ("report.json record", {**on_disk["thread"]["record"], "loadcell_gap": "wall"},
         {**on_disk["lockstep"]["record"], "loadcell_gap": "wall"}),
        ("trace.csv", _trace(tmp_path / "thread" / "trace.csv"),
         _trace(tmp_path / "lockstep" / "trace.csv")),
        ("bus log frames", frames["thread"], frames["lockstep"]),
    ):
        if a != b:
            differ.append(what)
    return differ, _stalled(thread) or _stalled(lockstep)


@pytest.mark.parametrize(("scenario", "controller", "deadband", "seed", "duration"), CASES)
def test_lockstep_gives_the_threaded_runs_trace_checks_and_bus_log(
        tmp_path, scenario, controller, deadband, seed, duration):
    tried = []
    for attempt in range(ATTEMPTS):
        differ, stalled = _differences(tmp_path / str(attempt), scenario, controller,
                                       deadband, seed, duration)
        if not differ:
            return
        if not stalled:
            pytest.fail(f"lock-step and thread runs differ with no stall of the host: {differ}")
        tried.append(differ)
    pytest.fail(f"lock-step and thread runs differ in {ATTEMPTS} of {ATTEMPTS} attempts: "
                f"{tried}")


def test_a_fast_run_with_no_bus_is_lockstep_and_the_other_links_stay_options():
    short = {"duration_s": 2.0}
    assert run_bench(RunOptions(**short)).report["bus"]["link"] == "lockstep"
    assert run_bench(RunOptions(link="thread", **short)).report["bus"]["spec"].startswith(
        "virtual:")
    assert run_bench(RunOptions(bus="virtual:lockstep-test-own", **short)
                     ).report["bus"]["link"] == "thread"
    for options, words in (
        (RunOptions(link="lockstep", fast=False, **short), "--realtime"),
        (RunOptions(link="lockstep", bus="virtual:x", **short), "--bus virtual:x"),
        (RunOptions(link="thread", bus="udp_multicast:239.74.163.9", **short), "--link process"),
        (RunOptions(link="process", **short), "slcan-pty"),
        (RunOptions(link="wire", **short), "lockstep, thread, process"),
        (RunOptions(link="thread", controller="external", bus="virtual:x", **short),
         "external"),
    ):
        with pytest.raises(ConfigError, match="--link") as info:
            run_bench(options)
        assert words in str(info.value)


# -- the bus itself --------------------------------------------------------------------------


class Clock:
    """A wall clock the test moves; ``sleep`` moves it, as time passes for a sleeping thread."""

    def __init__(self) -> None:
        self.now = 100.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.slept.append(seconds)
        self.now += seconds


_BUSES: list[LockstepBus] = []


@pytest.fixture(autouse=True)
def _shut_down():
    yield
    while _BUSES:
        _BUSES.pop().shutdown()


def _link(clock: Clock) -> tuple[LockstepBus, ControllerLogic]:
    bus = LockstepBus(clock=clock, sleep=clock.sleep)
    _BUSES.append(bus)
    logic = ControllerLogic(make_estimator("kf", dt_s=0.1), deadband_lbf=1.25, codec=CODEC,
                            now=clock())
    bus.connect(logic)
    return bus, logic


def _loadcell(counter: int, force_lbf: float = 20.0) -> can.Message:
    return CODEC.encode(LoadCell(force_lbf, counter, False, False, False))


def test_a_sent_frame_is_answered_before_send_returns_and_each_answer_received_once():
    clock = Clock()
    bus, logic = _link(clock)
    bus.send(CODEC.encode(Setpoint(25.0, 1.25, SetpointMode.REGULATE, 0)))
    assert logic.setpoint_lbf == 25.0
    sent = _loadcell(7)
    bus.send(sent)
    status, reply = bus.recv(0.0), bus.recv(0.0)
    assert isinstance(CODEC.decode(status), ControllerStatus)
    answer = CODEC.decode(reply)
    assert isinstance(answer, ValveCmd) and answer.echo_counter == 7
    assert answer.mode is ValveMode.REGULATE  # the Setpoint was taken before the LoadCell
    assert bus.recv(0.0) is None and clock.slept == []
    assert reply is not sent and status.is_rx and status.channel == bus.channel
    assert not hears_own_frames(bus)
    bus.shutdown()
    with pytest.raises(can.CanOperationError):
        bus.send(sent)


def test_the_node_gets_the_frames_bytes_never_the_senders_object():
    clock = Clock()
    bus, logic = _link(clock)
    seen = []
    logic.on_message = lambda msg, now: seen.append(msg) or []
    sent = _loadcell(1)
    bus.send(sent)
    sent.data[0] ^= 0xFF  # the bench mutating its frame after the send changes nothing sent
    assert seen[0] is not sent and seen[0].data != sent.data
    assert seen[0].data == bytearray(CODEC.encode(LoadCell(20.0, 1, False, False, False)).data)


def test_waiting_with_nothing_to_receive_runs_the_stubs_watchdog_and_heartbeat_on_its_clock():
    clock = Clock()
    bus, logic = _link(clock)
    bus.send(_loadcell(0))
    assert bus.recv(0.0) is not None and bus.recv(0.0) is not None  # status, reply
    # 0.3 s of silence: nothing due yet, the whole wait passes.
    assert bus.recv(0.3) is None and sum(clock.slept) == pytest.approx(0.3)
    # The watchdog trips 0.5 s after the last LoadCell, inside the next wait, and ends it.
    status = bus.recv(0.3)
    assert clock.now == pytest.approx(100.5)
    assert CODEC.decode(status).watchdog_tripped
    close = CODEC.decode(bus.recv(0.0))
    assert close.mode is ValveMode.WATCHDOG and not close.fill and not close.vent
    assert logic.stats().watchdog_trips == 1
    # Idle: a heartbeat every second of the clock, as from the stub's thread.
    first = bus.recv(5.0)
    assert isinstance(CODEC.decode(first), ControllerStatus)
    assert clock.now == pytest.approx(101.5)
    # A timer that fell due while the bench was busy goes out ahead of the next answer.
    clock.now += 1.2
    bus.send(_loadcell(9))
    kinds = [type(CODEC.decode(bus.recv(0.0))) for _ in range(3)]
    assert kinds == [ControllerStatus, ControllerStatus, ValveCmd]


def test_filters_apply_as_on_any_python_can_bus():
    clock = Clock()
    bus, _ = _link(clock)
    bus.set_filters([{"can_id": CODEC.frame_id(ValveCmd), "can_mask": 0x7FF}])
    bus.send(_loadcell(0))
    assert isinstance(CODEC.decode(bus.recv(0.0)), ValveCmd)  # the status was filtered out
    assert bus.recv(0.0) is None


def test_a_bug_in_the_node_is_counted_and_a_failing_timer_stops_it_as_on_a_thread():
    clock = Clock()
    bus, logic = _link(clock)

    def broken(msg, now):
        raise RuntimeError("bug")

    logic.on_message = broken
    bus.send(_loadcell(0))
    assert logic.stats().internal_errors == 1 and bus.recv(0.0) is None
    assert bus.node is logic

    def broken_tick(now):
        raise RuntimeError("timer bug")

    logic.on_tick = broken_tick
    clock.now += 10.0
    bus.send(_loadcell(1))
    assert bus.node is None and "timer bug" in bus.node_error
