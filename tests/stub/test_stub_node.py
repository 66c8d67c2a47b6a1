"""ControllerNode over python-can's virtual bus, on a thread: the reply contract and its edges."""

from __future__ import annotations

import subprocess
import sys
import time

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from stub_helpers import CODEC, BenchSide, kf_warmup_samples

from firmware_stub.node import ControllerNode
from hil.protocol import (
    ControllerState,
    ControllerStatus,
    FrameError,
    LoadCell,
    Setpoint,
    SetpointMode,
    ValveCmd,
    ValveMode,
    frame_crc,
)


def test_one_reply_per_frame_echoing_its_counter_with_heartbeat_first_and_every_tenth(
    bench_and_node,
):
    bench, node = bench_and_node(controller="kf", setpoint_lbf=10.0, deadband_lbf=1.25)
    bench.counter = 200  # cross the 255 -> 0 wrap
    statuses = 0
    for k in range(300):
        force = 10.0 + (8.0 if (k // 40) % 2 else -8.0)
        expected_counter = bench.counter
        reply, before = bench.step(force)
        assert reply.echo_counter == expected_counter
        assert not (reply.fill and reply.vent)
        assert reply.mode is ValveMode.REGULATE
        if k % 10 == 0:  # the first frame, then every 10th after it
            assert len(before) == 1 and isinstance(before[0], ControllerStatus), before
            assert before[0].state is ControllerState.RUN
            assert before[0].counter == statuses  # heartbeats counted, none sent in between
            statuses += 1
        else:
            assert before == []
    bench.expect_silence(0.2)  # no stray replies
    stats = node.stats()
    assert (stats.accepted, stats.replies, stats.rejected) == (300, 300, 0)


def test_sign_convention_too_heavy_fills_too_light_vents(bench_and_node):
    bench, _ = bench_and_node(controller="ma", ma_window=5, deadband_lbf=1.0)
    bench.send(Setpoint(setpoint_lbf=10.0, deadband_lbf=1.0, mode=SetpointMode.REGULATE))
    for _ in range(5):
        heavy, _ = bench.step(20.0)
    assert (heavy.fill, heavy.vent) == (True, False)
    assert heavy.estimate_lbf == 20.0
    for _ in range(5):
        light, _ = bench.step(0.0)
    assert (light.fill, light.vent) == (False, True)
    for _ in range(5):
        inside, _ = bench.step(10.5)
    assert (inside.fill, inside.vent) == (False, False)


def test_hold_until_a_setpoint_arrives_then_setpoint_frames_rule(bench_and_node):
    bench, _ = bench_and_node(controller="ma", ma_window=1, deadband_lbf=1.0)  # no --setpoint
    replies = [bench.step(50.0) for _ in range(10)]
    assert all(r.mode is ValveMode.HOLD and not (r.fill or r.vent) for r, _ in replies)
    status = replies[0][1][0]  # the heartbeat of the first accepted frame
    assert status.setpoint_missing and status.state is ControllerState.RUN
    bench.send(Setpoint(setpoint_lbf=10.0, deadband_lbf=2.0, mode=SetpointMode.REGULATE))
    reply, _ = bench.step(50.0)
    assert reply.mode is ValveMode.REGULATE and reply.fill
    reply, _ = bench.step(11.5)  # inside the new, wider band
    assert not (reply.fill or reply.vent)
    bench.send(Setpoint(setpoint_lbf=10.0, deadband_lbf=2.0, mode=SetpointMode.HOLD))
    reply, _ = bench.step(50.0)
    assert reply.mode is ValveMode.HOLD and not (reply.fill or reply.vent)
    for _ in range(8):  # to the 21st accepted frame: 10 after the 11th, which had a heartbeat
        reply, before = bench.step(50.0)
    assert before and not before[0].setpoint_missing


def test_sensor_fault_closes_valves_and_reports_fault(bench_and_node):
    bench, _ = bench_and_node(controller="kf", setpoint_lbf=0.0, deadband_lbf=1.0)
    warmup = kf_warmup_samples()  # the filter converges before it acts
    for _ in range(warmup + (-warmup) % 10):  # and the next accepted frame brings a heartbeat
        bench.step(30.0)
    reply, before = bench.step(30.0, sensor_fault=True)  # with a heartbeat
    assert reply.mode is ValveMode.FAULT and not (reply.fill or reply.vent)
    assert before[0].state is ControllerState.FAULT and before[0].sensor_fault
    reply, _ = bench.step(30.0)
    assert reply.mode is ValveMode.REGULATE and reply.fill


@pytest.mark.wallclock
def test_watchdog_trips_after_half_a_second_and_recovers(bench_and_node):
    bench, node = bench_and_node(controller="kf", setpoint_lbf=0.0, deadband_lbf=1.0)
    warmup = kf_warmup_samples()  # the filter converges before it acts
    for _ in range(warmup + (5 - warmup) % 10):  # and accepted #10 after the silence a heartbeat
        reply, _ = bench.step(30.0)
    assert reply.fill
    last = reply.echo_counter
    silence_started = time.monotonic()
    frames = bench.frames(0.8)
    cmds = [f for f in frames if isinstance(f, ValveCmd)]
    assert len(cmds) == 1, frames  # one watchdog command, not one per tick
    watchdog = cmds[0]
    assert watchdog.mode is ValveMode.WATCHDOG and not (watchdog.fill or watchdog.vent)
    assert watchdog.echo_counter == last
    status = [f for f in frames if isinstance(f, ControllerStatus)]
    assert status and status[0].watchdog_tripped and status[0].state is ControllerState.WATCHDOG
    assert node.stats().watchdog_trips == 1
    # while silent, the heartbeat goes on every 1 s of wall clock
    more = bench.frames(1.75 - (time.monotonic() - silence_started))
    idle = [f for f in more if isinstance(f, ControllerStatus)]
    assert len(idle) == 1 and idle[0].watchdog_tripped
    assert not [f for f in more if isinstance(f, ValveCmd)]
    # frames return, with whatever counter: accepted, regulating again
    bench.counter = 77
    reply, first = bench.step(30.0)
    # a new mission: its filter starts again from this sample and converges before it acts
    assert reply.echo_counter == 77 and reply.mode is ValveMode.REGULATE
    assert not (reply.fill or reply.vent)
    # the first frame of the new run brings a heartbeat, and so does the 10th after it
    after = [f for _ in range(10) for f in bench.step(30.0)[1]]
    for beats in (first, after):
        assert len(beats) == 1
        assert not beats[0].watchdog_tripped and beats[0].state is ControllerState.RUN


@pytest.mark.wallclock
def test_watchdog_timing(bench_and_node):
    bench, _ = bench_and_node(controller="ma", setpoint_lbf=0.0)
    before = time.monotonic()  # the stub's 0.5 s run from its receipt, inside step()
    bench.step(0.0)
    after = time.monotonic()
    while True:
        msg = bench.bus.recv(2.0)
        assert msg is not None, "watchdog never tripped"
        frame = CODEC.decode(msg)
        if isinstance(frame, ValveCmd):
            break
    tripped = time.monotonic()
    assert frame.mode is ValveMode.WATCHDOG
    assert tripped - before >= 0.5  # never early
    # Late only by what the load costs: no tight upper bound holds on a shared machine (the
    # 0.8 s window of the test above checks it is the 0.5 s watchdog, not the 1 s heartbeat).
    assert tripped - after < 10 * 0.5


def _status_after_sync(bench: BenchSide) -> ControllerStatus:
    """Send consecutive LoadCells until a heartbeat arrives; return it."""
    for _ in range(12):
        _, before = bench.step(0.0)
        if before:
            return before[-1]
    raise AssertionError("no heartbeat within 12 frames")


def test_bad_frames_are_counted_and_never_answered(bench_and_node):
    bench, node = bench_and_node(controller="kf", setpoint_lbf=0.0)
    for _ in range(3):
        bench.step(0.0)  # counters 0, 1, 2 accepted
    good = CODEC.encode(LoadCell(force_lbf=0.0, counter=3))
    bad_crc = can.Message(arbitration_id=0x100, is_extended_id=False, data=good.data[:7] + b"\0")
    if bad_crc.data == good.data:
        bad_crc.data[7] ^= 0xFF
    short = can.Message(arbitration_id=0x100, is_extended_id=False, data=good.data[:6])
    remote = can.Message(arbitration_id=0x100, is_extended_id=False, is_remote_frame=True, dlc=8)
    unknown = can.Message(arbitration_id=0x321, is_extended_id=False, data=bytes(8))
    extended = can.Message(arbitration_id=0x100, is_extended_id=True, data=good.data)
    data7 = bytes([0, 0, 0, 0, 5, 0, 0])  # Setpoint Mode 5: outside its value table
    out_of_range = can.Message(
        arbitration_id=0x080, is_extended_id=False, data=data7 + bytes([frame_crc(0x080, data7)])
    )
    stale = CODEC.encode(LoadCell(force_lbf=0.0, counter=2))  # repeats the last accepted
    for msg in (bad_crc, short, remote, unknown, extended, out_of_range, stale):
        bench.send(msg)
    bench.expect_silence(0.15)
    reply, _ = bench.exchange(LoadCell(force_lbf=0.0, counter=3))  # consecutive to 2: accepted
    assert reply.echo_counter == 3
    bench.send(LoadCell(force_lbf=0.0, counter=9))  # skipped 4..8: rejected, resync on 9
    bench.expect_silence(0.15)
    reply, _ = bench.exchange(LoadCell(force_lbf=0.0, counter=10))
    assert reply.echo_counter == 10
    bench.counter = 11
    status = _status_after_sync(bench)
    assert status.rejected_crc == 1
    assert status.rejected_length == 2
    assert status.rejected_unknown == 2
    assert status.rejected_range == 1
    assert status.rejected_counter == 2
    stats = node.stats()
    assert stats.rejected == 8 and stats.internal_errors == 0
    assert stats.replies == stats.accepted


def test_own_traffic_is_ignored_not_counted(bench_and_node):
    bench, node = bench_and_node(controller="ma")
    bench.send(
        ValveCmd(fill=True, vent=False, mode=ValveMode.REGULATE, echo_counter=1, estimate_lbf=0.0)
    )
    bench.send(ControllerStatus(state=ControllerState.RUN))
    bench.expect_silence(0.1)
    stats = node.stats()
    assert (stats.ignored, stats.rejected) == (2, 0)


def test_rejected_counters_saturate_at_255(bench_and_node):
    bench, node = bench_and_node(controller="ma")
    junk = can.Message(arbitration_id=0x7FF, is_extended_id=False, data=bytes(8))
    for _ in range(300):
        bench.send(junk)
    status = _status_after_sync(bench)
    assert status.rejected_unknown == 255
    assert node.stats().rejected_unknown == 300


# --- bad input: random frames at a running node --------------------------------------------

KNOWN_IDS = [0x080, 0x100, 0x101, 0x700]

RANDOM_RAW = st.builds(
    lambda frame_id, extended, data, remote: can.Message(
        arbitration_id=frame_id,
        is_extended_id=extended,
        is_remote_frame=remote,
        data=None if remote else data,
        dlc=len(data),
        check=False,
    ),
    frame_id=st.one_of(st.sampled_from(KNOWN_IDS), st.integers(0, 0x7FF)),
    extended=st.booleans(),
    data=st.binary(max_size=8),
    remote=st.booleans(),
)
VALID_LOADCELL = st.builds(
    lambda counter, force, fault: CODEC.encode(
        LoadCell(force_lbf=force, counter=counter, sensor_fault=fault)
    ),
    counter=st.integers(0, 6),
    force=st.floats(-500, 500),
    fault=st.booleans(),
)
CORRUPTED = st.builds(
    lambda msg, flip: can.Message(
        arbitration_id=msg.arbitration_id,
        is_extended_id=False,
        data=bytes(b ^ (flip if i == 7 else 0) for i, b in enumerate(msg.data)),
    ),
    VALID_LOADCELL,
    st.integers(1, 255),
)
VALID_SETPOINT = st.builds(
    lambda sp, db: CODEC.encode(Setpoint(setpoint_lbf=sp, deadband_lbf=db)),
    st.floats(-100, 100),
    st.floats(0, 10),
)


def _expected_outcomes(frames: list[can.Message]) -> tuple[dict[str, int], list[int]]:
    """The spec, applied independently: per-kind reject counts and the counters to be echoed."""
    counts = dict.fromkeys(["crc", "length", "unknown_id", "range", "counter", "ignored"], 0)
    accepted: list[int] = []
    last = None
    for msg in frames:
        if msg.arbitration_id in (0x101, 0x700) and not msg.is_extended_id:
            counts["ignored"] += 1
            continue
        try:
            frame = CODEC.decode(msg)
        except FrameError as error:
            counts[error.kind] += 1
            continue
        if isinstance(frame, LoadCell):
            if last is None or frame.counter == (last + 1) & 0xFF:
                accepted.append(frame.counter)
            else:
                counts["counter"] += 1
            last = frame.counter
    return counts, accepted


def _wait_until_received(node: ControllerNode, n: int, timeout: float = 5.0) -> None:
    end = time.monotonic() + timeout
    while node.stats().received < n:
        assert time.monotonic() < end, f"node handled {node.stats().received} of {n} frames"
        time.sleep(0.005)


@settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    frames=st.lists(st.one_of(RANDOM_RAW, VALID_LOADCELL, CORRUPTED, VALID_SETPOINT), max_size=60)
)
def test_random_frames_never_crash_the_node_and_every_bad_one_is_counted(channel, frames):
    stub_bus = can.Bus(interface="virtual", channel=channel)
    bench_bus = can.Bus(interface="virtual", channel=channel)
    node = ControllerNode(stub_bus, controller="kf", setpoint_lbf=0.0).start()
    try:
        for msg in frames:
            bench_bus.send(msg)
        _wait_until_received(node, len(frames))
        counts, accepted = _expected_outcomes(frames)
        stats = node.stats()
        assert stats.internal_errors == 0 and stats.recv_errors == 0
        assert stats.rejected_crc == counts["crc"]
        assert stats.rejected_length == counts["length"]
        assert stats.rejected_unknown == counts["unknown_id"]
        assert stats.rejected_range == counts["range"]
        assert stats.rejected_counter == counts["counter"]
        assert stats.ignored == counts["ignored"]
        assert stats.accepted == stats.replies == len(accepted)
        got = []
        while (msg := bench_bus.recv(0)) is not None:
            got.append(CODEC.decode(msg))
        assert [f.echo_counter for f in got if isinstance(f, ValveCmd)] == accepted

        # then twelve consecutive frames: at least eleven accepted, so a heartbeat reports
        sync = [CODEC.encode(LoadCell(force_lbf=0.0, counter=c)) for c in range(100, 112)]
        for msg in sync:
            bench_bus.send(msg)
        statuses = []
        while True:  # until the answer to the last sync frame, which is surely accepted
            msg = bench_bus.recv(2.0)
            assert msg is not None, "the node stopped answering"
            frame = CODEC.decode(msg)
            if isinstance(frame, ControllerStatus):
                statuses.append(frame)
            elif frame.echo_counter == 111:
                break
        counts, _ = _expected_outcomes(frames + sync)
        status = statuses[-1]
        assert status.rejected_crc == min(counts["crc"], 255)
        assert status.rejected_length == min(counts["length"], 255)
        assert status.rejected_unknown == min(counts["unknown_id"], 255)
        assert status.rejected_range == min(counts["range"], 255)
        assert status.rejected_counter == min(counts["counter"], 255)
    finally:
        node.stop()
        stub_bus.shutdown()
        bench_bus.shutdown()


def test_the_stub_never_imports_the_plant_or_the_sensor_models():
    code = (
        "import sys, firmware_stub.cli, firmware_stub.node, firmware_stub.slcan_device\n"
        "bad = sorted(m for m in sys.modules if m.startswith(('hil.plant', 'hil.sensors')))\n"
        "print(bad)\n"
        "sys.exit(1 if bad else 0)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_a_bus_that_keeps_failing_stops_the_node_with_a_clear_error(channel):
    from hil.errors import BusError

    bus = can.Bus(interface="virtual", channel=channel)
    node = ControllerNode(bus, controller="ma", max_recv_errors=20).start()
    assert node.is_running()
    bus.shutdown()  # every recv on a closed virtual bus raises CanOperationError
    end = time.monotonic() + 3.0
    while node.is_running() and time.monotonic() < end:
        time.sleep(0.01)
    assert not node.is_running()
    assert isinstance(node.error, BusError)
    assert "20 receive errors in a row" in str(node.error)
    assert node.stats().recv_errors == 20
    try:
        node.run()  # in the foreground the same failure raises
    except BusError as error:
        assert "receive errors in a row" in str(error)
    else:
        raise AssertionError("run() returned on a dead bus")


@pytest.mark.parametrize("controller", ["ma", "kf"])
def test_a_watchdog_trip_starts_a_new_mission(bench_and_node, controller):
    bench, _ = bench_and_node(controller=controller, setpoint_lbf=15.0, deadband_lbf=5.0)
    for _ in range(30):
        reply, _ = bench.step(15.0)
    assert reply.estimate_lbf == pytest.approx(15.0, abs=0.01)
    time.sleep(0.7)  # the watchdog trips
    tripped = [f for f in bench.frames(0.1) if isinstance(f, ValveCmd)]
    assert [f.mode for f in tripped] == [ValveMode.WATCHDOG]
    assert tripped[0].estimate_lbf == pytest.approx(15.0, abs=0.01)  # the old mission's
    bench.counter = 0  # a new run starts its counter again
    reply, _ = bench.step(45.0)
    # The first sample of the new mission is its estimate, not a blend with the old 15 lbf.
    assert reply.estimate_lbf == pytest.approx(45.0, abs=0.01)
    if controller == "kf":  # a new mission's filter converges again before it acts
        assert not (reply.fill or reply.vent)
        for _ in range(kf_warmup_samples() - 1):
            reply, _ = bench.step(45.0)
    assert reply.fill and not reply.vent
