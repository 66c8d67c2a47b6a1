"""CRC-8/SAE-J1850, the checksum in byte 7 of every frame of ``fixtures/vbs.dbc``.

Parameters (the Rocksoft model): width 8, polynomial 0x1D, initial value 0xFF, final XOR 0xFF,
input and output not reflected. Check value: ``crc8_sae_j1850(b"123456789") == 0x4B``.

A frame's CRC covers nine bytes: the arbitration ID low byte, the ID high byte, then data bytes
0 to 6. Covering the ID means a frame that arrives under the wrong identifier fails its check.

>>> hex(crc8_sae_j1850(b"123456789"))
'0x4b'
>>> frame_crc(0x100, bytes(7)) == crc8_sae_j1850(bytes([0x00, 0x01]) + bytes(7))
True
"""

from __future__ import annotations

POLYNOMIAL = 0x1D
INIT = 0xFF
XOR_OUT = 0xFF


def _make_table(polynomial: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ polynomial) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_TABLE = _make_table(POLYNOMIAL)


def crc8_update(register: int, data: bytes | bytearray | memoryview) -> int:
    """Feed ``data`` into a CRC register (before the final XOR) and return the new register."""
    table = _TABLE
    for byte in data:
        register = table[register ^ byte]
    return register


def crc8_sae_j1850(data: bytes | bytearray | memoryview) -> int:
    """The CRC-8/SAE-J1850 of ``data``."""
    return crc8_update(INIT, data) ^ XOR_OUT


def id_register(arbitration_id: int) -> int:
    """The CRC register after the two ID bytes of a frame: precompute once per message."""
    return crc8_update(INIT, bytes((arbitration_id & 0xFF, (arbitration_id >> 8) & 0xFF)))


def frame_crc(arbitration_id: int, data7: bytes | bytearray | memoryview) -> int:
    """The CRC byte of a frame: over ID low byte, ID high byte and the first seven data bytes."""
    return crc8_update(id_register(arbitration_id), data7[:7]) ^ XOR_OUT
