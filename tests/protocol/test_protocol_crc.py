"""CRC-8/SAE-J1850: the known-answer vector and an independent bitwise implementation."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from hil.protocol import crc8_sae_j1850, frame_crc


def _bitwise_reference(data: bytes) -> int:
    """Straight from the definition: poly 0x1D, init 0xFF, xorout 0xFF, MSB first."""
    register = 0xFF
    for byte in data:
        for bit in range(7, -1, -1):
            top = (register >> 7) ^ ((byte >> bit) & 1)
            register = (register << 1) & 0xFF
            if top:
                register ^= 0x1D
    return register ^ 0xFF


def test_check_value():
    assert crc8_sae_j1850(b"123456789") == 0x4B
    assert _bitwise_reference(b"123456789") == 0x4B


def test_empty_input_is_init_xor_out():
    assert crc8_sae_j1850(b"") == 0x00


@given(st.binary(max_size=64))
def test_table_agrees_with_bitwise_definition(data):
    assert crc8_sae_j1850(data) == _bitwise_reference(data)


@given(st.integers(0, 0x7FF), st.binary(min_size=7, max_size=7))
def test_frame_crc_covers_id_low_high_then_data(arbitration_id, data):
    expected = _bitwise_reference(bytes([arbitration_id & 0xFF, arbitration_id >> 8]) + data)
    assert frame_crc(arbitration_id, data) == expected


def test_frame_crc_depends_on_the_id():
    data = bytes(7)
    assert frame_crc(0x100, data) != frame_crc(0x101, data)
