"""E2E alive counters (AUTOSAR E2E P01/P02) that no role carries belong to each sender, and a
receiver checks their sequence (docs/protocol.md, "Integrity schemes").

The codec :func:`load_codec` returns is cached and shared by every node in a process (the bench,
the stub's thread or lock-step link, a test's own node); a node's E2E counters are its own state,
in its :meth:`~hil.protocol.Codec.endpoint`. A receiver's endpoint rejects a repeated or skipped
own counter as AUTOSAR's E2E_P01Check/E2E_P02Check does (REPEATED, WRONGSEQUENCE; a step up to
``max_delta_counter`` is OKSOMELOST, taken): the stub counts it as ``RejectedCounter``, the bench
as a rejected frame (kind ``counter``) in report.json's ``bus.rejected``.
"""

from __future__ import annotations

import can
import pytest

from firmware_stub.controllers import make_estimator
from firmware_stub.node import ControllerLogic
from hil.errors import ProtocolError
from hil.protocol import FrameError, LoadCell, Setpoint, SetpointMode, ValveCmd, load_codec
from hil.runner.controller import virtual_channel
from hil.runner.run import RunOptions, run_bench
from tests.protocol.mappings import FD_MUX, own_counter_mapping
from tests.runner.misbehaving import MisbehavingNode


def _alive(codec, msg: can.Message) -> int:
    return codec.message(ValveCmd).decode(bytes(msg.data), decode_choices=False)["Alive"]


def _logic(codec) -> ControllerLogic:
    logic = ControllerLogic(make_estimator("ma", dt_s=0.1), deadband_lbf=1.25, codec=codec)
    target = Setpoint(30.0, None, SetpointMode.REGULATE)
    logic.on_message(load_codec(FD_MUX["dbc"], FD_MUX["mapping"]).encode(target), 0.0)
    return logic


def test_two_nodes_in_one_process_count_their_own_e2e_counters():
    # Two stubs on the one cached codec (a bench and a stub share it the same way): each sends
    # its ValveCmd's E2E P02 counter 0, 1, 2, ..., not every other value of one shared count.
    codec = load_codec(FD_MUX["dbc"], FD_MUX["mapping"])
    a, b = _logic(codec), _logic(codec)
    seen: dict[str, list[int]] = {"a": [], "b": []}
    for k in range(20):
        msg = codec.encode(LoadCell(30.0, k % 15))
        for name, logic in (("a", a), ("b", b)):
            seen[name] += [_alive(codec, m) for m in logic.on_message(msg, 0.1 * k)
                           if codec.frame_type(m.arbitration_id, m.is_extended_id) is ValveCmd]
    assert seen["a"] == [k % 16 for k in range(20)]
    assert seen["b"] == seen["a"]


def test_the_shared_codec_keeps_no_counter_state():
    codec = load_codec(FD_MUX["dbc"], FD_MUX["mapping"])
    with pytest.raises(ProtocolError, match=r"E2E counter Alive is the sender's own.*endpoint"):
        codec.encode(ValveCmd(fill=False, vent=False, estimate_lbf=0.0))
    msg = codec.endpoint().encode(ValveCmd(fill=False, vent=False, estimate_lbf=0.0))
    assert codec.decode(msg) == codec.decode(msg)  # a bystander's reading checks no sequence


def test_a_receiver_rejects_a_repeated_or_skipped_e2e_counter():
    codec = load_codec(FD_MUX["dbc"], FD_MUX["mapping"])
    sender, receiver = codec.endpoint(), codec.endpoint()
    m = [sender.encode(ValveCmd(fill=False, vent=True, estimate_lbf=1.0)) for _ in range(5)]
    assert receiver.decode(m[0]).vent  # the first is taken whatever its counter
    with pytest.raises(FrameError, match=r"E2E counter Alive 0 after 0: repeated") as error:
        receiver.decode(m[0])
    assert error.value.kind == "counter"
    receiver.decode(m[1])
    with pytest.raises(FrameError, match=r"Alive 3 after 1: wrong sequence"):
        receiver.decode(m[3])  # one lost: MaxDeltaCounter 1 takes none
    receiver.decode(m[4])  # judged against the rejected one: one bad frame costs one frame
    receiver.resync()
    receiver.decode(m[2])


def test_max_delta_counter_takes_frames_lost_on_the_way(tmp_path):
    path = tmp_path / "lossy.toml"
    path.write_text(FD_MUX["mapping"].read_text().replace(
        'counter = "Alive", data_ids', 'counter = "Alive", max_delta_counter = 2, data_ids'))
    codec = load_codec(FD_MUX["dbc"], path)
    sender, receiver = codec.endpoint(), codec.endpoint()
    m = [sender.encode(ValveCmd(fill=False, vent=True, estimate_lbf=1.0)) for _ in range(6)]
    receiver.decode(m[0])
    receiver.decode(m[2])  # OKSOMELOST
    with pytest.raises(FrameError, match="Alive 5 after 2: wrong sequence"):
        receiver.decode(m[5])


def test_max_delta_counter_is_validated(tmp_path):
    from hil.errors import ConfigError

    path = tmp_path / "bad.toml"
    path.write_text(FD_MUX["mapping"].read_text().replace(
        'counter = "Alive", data_ids', 'counter = "Alive", max_delta_counter = 15, data_ids'))
    with pytest.raises(ConfigError, match=r"valve\.integrity\.max_delta_counter.*1 to 14"):
        load_codec(FD_MUX["dbc"], path)


def test_the_stub_rejects_an_own_e2e_loadcell_counter_out_of_sequence(tmp_path):
    opts = own_counter_mapping(tmp_path)
    codec = load_codec(opts["dbc"], opts["mapping"])
    assert not codec.has(LoadCell, "counter") and codec.has_counter(LoadCell)
    logic = ControllerLogic(make_estimator("ma", dt_s=0.1), deadband_lbf=1.25, codec=codec)
    bench = codec.endpoint()
    frames = [bench.encode(LoadCell(30.0, None)) for _ in range(6)]
    replies = []
    for t, msg in zip((0.0, 0.1, 0.2, 0.3, 0.4), (frames[0], frames[1], frames[1], frames[2],
                                                   frames[4]), strict=True):
        replies.append(len(logic.on_message(msg, t)))
    assert replies == [1, 1, 0, 1, 0]  # the copy and the skip are not answered
    assert logic.stats().rejected_counter == 2 and logic.stats().accepted == 3
    # After a silence longer than the watchdog a new sender starts again from 0: taken.
    logic.on_tick(1.0)
    assert logic.stats().watchdog_trips == 1
    assert len(logic.on_message(codec.endpoint().encode(LoadCell(30.0, None)), 1.1)) == 1


class _StuckAliveNode(MisbehavingNode):
    """Answers every LoadCell, but every 5th answer is the previous one's frame again (an E2E
    counter that did not advance): a receiver must not take it as new."""

    def __init__(self, channel: str):
        super().__init__(channel, load_codec(FD_MUX["dbc"], FD_MUX["mapping"]))
        self.sender = self.codec.endpoint()
        self.repeated = 0

    def _main(self) -> None:
        key = self.codec.frame_key(LoadCell)
        last, n = None, 0
        while not self._stop.is_set():
            msg = self.bus.recv(timeout=0.05)
            if msg is None or (msg.arbitration_id, msg.is_extended_id) != key:
                continue
            n += 1
            if last is not None and n % 5 == 0:
                self.repeated += 1
            else:
                last = self.sender.encode(ValveCmd(fill=False, vent=False, estimate_lbf=0.0))
            self.bus.send(last)


def test_the_bench_rejects_a_valvecmd_whose_e2e_counter_repeats():
    channel = virtual_channel()
    with _StuckAliveNode(channel) as node:
        result = run_bench(RunOptions(duration_s=10, controller="external",
                                      bus=f"virtual:{channel}", reply_timeout_s=0.2, **FD_MUX))
    assert node.repeated >= 15
    assert result.loop.rejected["counter"] == node.repeated
    assert result.check("timing.missed_replies").value == node.repeated
    assert result.verdict.value == "fail"
    assert result.report["bus"]["rejected"]["counter"] == node.repeated


def test_a_run_with_own_e2e_counters_both_ways_rejects_nothing(tmp_path):
    # The bench's LoadCell (E2E P01) and the stub's ValveCmd (E2E P02) each count their own
    # counter on their own node: the stub's thread and the bench share the cached codec.
    opts = own_counter_mapping(tmp_path)
    result = run_bench(RunOptions(scenario="paper-step", controller="ma", deadband_lbf=5.0,
                                  duration_s=20, out_dir=tmp_path / "run", **opts))
    assert result.loop.rejected.total() == 0, result.loop.rejected
    assert result.check("timing.missed_replies").value == 0
    # A bystander reads the LoadCell's own counter off the wire: it can judge foreign frames.
    from hil.observer import observe_log

    observer = observe_log(tmp_path / "run" / "bus.blf", load_codec(opts["dbc"], opts["mapping"]))
    assert "bus.foreign_frames" not in observer.record().not_judged
    assert observer.pairing.answered == 200 and not observer.record().foreign_frames
