"""Integrity schemes against published check values and the AUTOSAR specification's examples."""

from __future__ import annotations

import itertools
from pathlib import Path

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.paths import fixtures_dir
from hil.protocol import FrameError, LoadCell, ValveCmd, load_codec
from hil.protocol.integrity import (
    CRC8_H2F,
    PRESETS,
    SAE_J1850,
    CrcModel,
    CrcScheme,
    E2EProfile1,
    E2EProfile2,
    Field,
)

DATA = Path(__file__).parent / "data"

CHECK = b"123456789"


@pytest.mark.parametrize(("name", "check"), [
    # reveng's catalogue of parametrised CRC algorithms: check = CRC of "123456789"
    ("crc-8/sae-j1850", 0x4B), ("crc-8/autosar", 0xDF), ("crc-8/gsm-a", 0x37),
    ("crc-8/smbus", 0xF4), ("crc-8/maxim-dow", 0xA1), ("crc-16/ccitt-false", 0x29B1),
    ("crc-16/xmodem", 0x31C3), ("crc-16/kermit", 0x2189), ("crc-16/arc", 0xBB3D),
    ("crc-16/modbus", 0x4B37),
])
def test_published_check_values(name, check):
    assert PRESETS[name](CHECK) == check


# AUTOSAR SWS CRC Library, 7.2.1.1 and 7.2.1.2: the examples for CRC8 (SAE J1850) and CRC8H2F.
@pytest.mark.parametrize(("data", "j1850", "h2f"), [
    ("00 00 00 00", 0x59, 0x12), ("F2 01 83", 0x37, 0xC2), ("0F AA 00 55", 0x79, 0xC6),
    ("00 FF 55 11", 0xB8, 0x77), ("33 22 55 AA BB CC DD EE FF", 0xCB, 0x11),
    ("92 6B 55", 0x8C, 0x33), ("FF FF FF FF", 0x74, 0x6C),
])
def test_autosar_crc_library_examples(data, j1850, h2f):
    raw = bytes.fromhex(data)
    assert SAE_J1850(raw) == j1850
    assert CRC8_H2F(raw) == h2f


def _bitwise(model: CrcModel, data: bytes) -> int:
    """The Rocksoft model written out bit by bit (no table, no pre-reflected register)."""
    def reflect(v, n):
        return int(f"{v:0{n}b}"[::-1], 2)
    top, mask = 1 << (model.width - 1), (1 << model.width) - 1
    reg = model.init
    for byte in data:
        byte = reflect(byte, 8) if model.reflect_in else byte
        for bit in range(7, -1, -1):
            feed = ((reg & top) != 0) ^ ((byte >> bit) & 1)
            reg = (reg << 1) & mask
            if feed:
                reg ^= model.poly
    if model.reflect_out:
        reg = reflect(reg, model.width)
    return reg ^ model.xor_out


@given(st.sampled_from(sorted(PRESETS)), st.binary(max_size=40))
def test_table_engine_agrees_with_the_bitwise_definition(name, data):
    assert PRESETS[name](data) == _bitwise(PRESETS[name], data)


def test_crc_scheme_covers_the_id_then_the_chosen_bytes():
    model = PRESETS["crc-16/ccitt-false"]
    scheme = CrcScheme(model, Field((6, 7)), range(6), "be32", "CRC-16/CCITT-FALSE")
    data = bytearray(bytes.fromhex("0102030405060000"))
    scheme.seal(0x18FF1020, data, 0)
    expected = model(bytes.fromhex("18FF1020") + bytes.fromhex("010203040506"))
    assert data[6:8] == expected.to_bytes(2, "big")
    assert scheme.check(0x18FF1020, data, 0) is None
    assert "expected" in scheme.check(0x18FF1021, data, 0)  # another ID fails


def test_e2e_profile1_crc_by_data_id_mode():
    """E2E_P01: CRC-8 0x1D with start 0x00 and no final XOR (the library's 0xFF start and XOR
    undone) over the Data ID bytes as the mode says, then the bytes but the CRC's."""
    plain = PRESETS["crc-8/gsm-a"]
    data = bytearray(bytes.fromhex("00 03 11 22 33 44 55 66"))  # CRC byte 0, counter 3
    for mode, prefix in (("both", b"\x34\x12"), ("low", b"\x34"), ("nibble", b"\x34\x00"),
                         ("alt", b"\x12")):  # odd counter: the high byte
        scheme = E2EProfile1(Field((0,)), 8, 0x1234, mode, "Counter")
        scheme.seal(0, data, 3)
        assert data[0] == plain(prefix + bytes(data[1:])), mode
        assert scheme.check(0, data, 3) is None
    assert E2EProfile1(Field((0,)), 8, 0x1234, "alt", None).crc(data, 2) == plain(
        b"\x34" + bytes(data[1:]))
    assert "invalid" in E2EProfile1(Field((0,)), 8, 0x1234, "both", None).check(0, data, 15)
    # A published check value of the engine E2E P01 runs: CRC-8/GSM-A("123456789") = 0x37.
    assert plain(CHECK) == 0x37


def test_e2e_profile2_appends_the_data_id_of_the_counter():
    ids = list(range(0x10, 0x20))
    scheme = E2EProfile2(Field((0,)), 8, ids, "Counter")
    data = bytearray(bytes.fromhex("00 05 AA BB CC DD EE FF"))
    scheme.seal(0, data, 5)
    assert data[0] == CRC8_H2F(bytes(data[1:]) + bytes([ids[5]]))
    assert scheme.check(0, data, 5) is None
    assert scheme.check(0, data, 6) is not None  # another counter, another Data ID


def test_alt_dbc_frames_carry_a_crc16_over_the_29_bit_id():
    codec = load_codec(fixtures_dir() / "vbs-alt.dbc", fixtures_dir() / "vbs-alt.toml")
    msg = codec.encode(LoadCell(force_lbf=12.5, counter=9))
    assert msg.is_extended_id and msg.arbitration_id == 0x18FF1020
    expected = PRESETS["crc-16/ccitt-false"](
        msg.arbitration_id.to_bytes(4, "big") + bytes(msg.data[:6]))
    assert int.from_bytes(msg.data[6:8], "big") == expected
    bad = can.Message(arbitration_id=msg.arbitration_id, is_extended_id=True,
                      data=bytes(msg.data[:7]) + bytes([msg.data[7] ^ 1]))
    with pytest.raises(FrameError,
                       match=r"CRC bytes 6-7 are .*\(CRC-16/CCITT-FALSE over the 4 ID") as error:
        codec.decode(bad)
    assert error.value.kind == "crc"


def test_e2e_mapping_sends_the_counter_and_checks_the_crc():
    codec = load_codec(DATA / "vbs-fd-mux.dbc", DATA / "vbs-fd-mux.toml")
    assert codec.counter_modulus(LoadCell) == 15  # E2E P01: 0..14
    msg = codec.encode(LoadCell(force_lbf=1.0, counter=14))
    assert msg.is_fd and msg.is_extended_id and len(msg.data) == 16
    plain = PRESETS["crc-8/gsm-a"]
    assert msg.data[2] == plain(b"\x34\x12" + bytes(msg.data[:2]) + bytes(msg.data[3:]))
    # The valve frame's E2E P02 counter is the sender's own: it steps per frame, 0..15.
    sender, receiver = codec.endpoint(), codec.endpoint()
    frames = [sender.encode(ValveCmd(fill=False, vent=True, estimate_lbf=0.0))
              for _ in range(17)]
    assert all(receiver.decode(m).vent for m in frames)  # each passes its E2E checks
    counters = [m.data[1] & 0x0F for m in frames]
    assert all((b - a) % 16 == 1 for a, b in itertools.pairwise(counters))
    classic = can.Message(arbitration_id=msg.arbitration_id, is_extended_id=True,
                          data=bytes(msg.data[:8]))
    with pytest.raises(FrameError, match="expected a CAN FD data frame of 16 bytes"):
        codec.decode(classic)
