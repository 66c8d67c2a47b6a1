"""fixtures/vbs.dbc: loads with cantools strict, documents itself, reads with the cantools CLI."""

from __future__ import annotations

import subprocess
import sys

import cantools
import pytest

from hil.paths import dbc_path
from hil.protocol import LoadCell, ValveCmd, ValveMode, load_codec

EXPECTED = {
    # name: (ID, cycle ms, sender)
    "Setpoint": (0x080, 1000, "Mission"),
    "LoadCell": (0x100, 100, "Bench"),
    "ValveCmd": (0x101, None, "Controller"),
    "ControllerStatus": (0x700, 1000, "Controller"),
}


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(dbc_path(), strict=True)


def test_loads_strict_with_the_agreed_messages(db):
    assert sorted(node.name for node in db.nodes) == ["Bench", "Controller", "Mission"]
    assert {m.name for m in db.messages} == set(EXPECTED)
    for name, (frame_id, cycle_ms, sender) in EXPECTED.items():
        message = db.get_message_by_name(name)
        assert message.frame_id == frame_id
        assert not message.is_extended_frame
        assert message.length == 8
        assert message.cycle_time == cycle_ms
        assert message.senders == [sender]
        crc = message.get_signal_by_name("CRC")
        assert (crc.start, crc.length, crc.byte_order) == (56, 8, "little_endian")
        assert all(s.byte_order == "little_endian" for s in message.signals)


def test_every_message_documents_crc_coverage(db):
    for message in db.messages:
        assert "CRC-8/SAE-J1850" in message.comment, message.name
        assert "data bytes 0-6" in message.comment, message.name
        low, high = message.frame_id & 0xFF, message.frame_id >> 8
        assert f"ID bytes {low:02X} {high:02X}" in message.comment, message.name
        assert "0x1D" in message.get_signal_by_name("CRC").comment


def test_polynomial_and_sign_convention_in_the_file():
    text = dbc_path().read_text()
    for needle in ("polynomial 0x1D", "initial value 0xFF", "final XOR 0xFF", "0x4B", "opens Fill"):
        assert needle in text


def test_value_tables(db):
    assert db.get_message_by_name("Setpoint").get_signal_by_name("Mode").choices == {
        0: "HOLD",
        1: "REGULATE",
    }
    mode = db.get_message_by_name("ValveCmd").get_signal_by_name("Mode").choices
    assert {int(k): str(v) for k, v in mode.items()} == {
        0: "HOLD",
        1: "REGULATE",
        2: "WATCHDOG",
        3: "FAULT",
    }
    state = db.get_message_by_name("ControllerStatus").get_signal_by_name("State").choices
    assert [str(v) for v in state.values()] == ["INIT", "RUN", "WATCHDOG", "FAULT"]


def _cantools_cli(*args: str, stdin: str) -> str:
    result = subprocess.run(
        [sys.executable, "-m", "cantools", *args],
        input=stdin,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return result.stdout


def test_cantools_decode_reads_a_candump_line_of_our_frame():
    codec = load_codec()
    msg = codec.encode(LoadCell(force_lbf=-12.34, counter=201, motors_running=True))
    line = f"  vcan0  100   [8]  {msg.data.hex(' ').upper()}\n"
    out = _cantools_cli("decode", str(dbc_path()), stdin=line)
    assert "LoadCell(" in out
    assert "Force_lbf: -12.34 lbf" in out
    assert "Counter: 201" in out
    assert "MotorsRunning: 1" in out
    assert f"CRC: {msg.data[7]}" in out


def test_cantools_decode_single_line_shows_value_table_names():
    codec = load_codec()
    msg = codec.encode(
        ValveCmd(fill=False, vent=True, mode=ValveMode.WATCHDOG, echo_counter=9, estimate_lbf=-3.5)
    )
    line = f"(12.5) vcan0 101#{msg.data.hex().upper()}\n"
    out = _cantools_cli("decode", "--single-line", str(dbc_path()), stdin=line)
    assert "ValveCmd(Fill: 0, Vent: 1, Mode: WATCHDOG, EchoCounter: 9, Estimate_lbf: -3.5 lbf" in (
        out
    )


def test_cantools_dump_lists_every_message():
    out = _cantools_cli("dump", str(dbc_path()), stdin="")
    for name, (frame_id, cycle_ms, _sender) in EXPECTED.items():
        assert f"Name:           {name}" in out
        assert f"Id:             0x{frame_id:x}" in out
        if cycle_ms:
            assert f"Cycle time:     {cycle_ms} ms" in out
