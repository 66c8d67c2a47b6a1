"""Playback under the ``any`` reply contract pairs as the loop does (hil.runner.pairing): a
command answers the newest LoadCell, a LoadCell a newer one has followed is missed, and a second
command in one period answers nothing."""

from __future__ import annotations

import threading

import can

from hil.protocol import LoadCell, ValveCmd, ValveMode, load_codec
from hil.pytest_plugin.player import HilLink
from hil.runner.controller import ControllerUnderTest, virtual_channel
from tests.protocol.mappings import counterless_mapping


def test_a_second_reply_in_one_period_answers_no_older_loadcell(tmp_path):
    codec = load_codec(mapping=counterless_mapping(tmp_path))
    assert codec.reply_contract == "any"
    channel = virtual_channel()
    bench = can.Bus(interface="virtual", channel=channel)
    node = can.Bus(interface="virtual", channel=channel)
    seen, done = [], threading.Event()

    def responder():  # ignores the first LoadCell, answers the second twice
        while len(seen) < 2:
            msg = node.recv(timeout=2.0)
            if msg is None:
                break
            if msg.arbitration_id == codec.frame_id(LoadCell):
                seen.append(msg)
                if len(seen) == 2:
                    for _ in range(2):
                        node.send(codec.encode(ValveCmd(False, False, ValveMode.REGULATE,
                                                     estimate_lbf=31.0)))
        done.set()

    thread = threading.Thread(target=responder, daemon=True)
    thread.start()
    frames = []
    for k, t in enumerate((0.0, 0.1)):
        msg = codec.encode(LoadCell(30.0 + k, None))
        msg.timestamp = t
        frames.append(msg)
    link = HilLink(bench, codec, f"virtual:{channel}", ControllerUnderTest(), "external",
                   fast=False)
    try:
        playback = link.play(frames, reply_timeout_s=0.3)
    finally:
        done.wait(3.0)
        link.close()
        node.shutdown()
    assert list(playback.answered) == [False, True]
    assert playback.unmatched_replies == 1
