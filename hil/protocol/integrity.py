"""Integrity schemes of a frame: none, a CRC (any Rocksoft-model CRC-8/16), AUTOSAR E2E P01/P02.

A scheme is chosen per message in the mapping (:mod:`hil.protocol.mapping`, table
``[integrity]`` or ``[<role>.integrity]``). The codec packs the signals first, with the CRC field
(and an E2E counter the mapping gives no role) at 0, then calls :meth:`Scheme.seal`, which writes
the CRC bytes in place; on receive :meth:`Scheme.check` recomputes them before any signal is read.

- ``none``: nothing is added or checked.
- ``crc8-sae-j1850``: today's scheme of ``fixtures/vbs.dbc``: CRC-8/SAE-J1850 (poly 0x1D, init
  0xFF, xorout 0xFF, not reflected) over the ID low byte, the ID high byte, then every data byte
  but the CRC's.
- ``crc``: any CRC of width 8 or 16 in the Rocksoft model (``poly``, ``init``, ``xor_out``,
  ``reflect_in``, ``reflect_out``), over the data bytes ``bytes`` (default: all but the CRC's),
  preceded by the arbitration ID as ``id`` says (``none``, ``le16``, ``be16``, ``le32``,
  ``be32``). ``preset`` names a catalogued CRC (:data:`PRESETS`) for the parameters.
- ``e2e-p1``: AUTOSAR E2E profile 1: CRC-8/SAE-J1850's polynomial with start value and final XOR
  0x00 (the library's 0xFF start and XOR undone), over the Data ID (``data_id_mode`` ``both``: low
  then high byte; ``alt``: low byte on even counters, high on odd; ``low``: low byte only;
  ``nibble``: low byte, the high byte taken as 0 and its low nibble sent in the data) and then
  the data bytes but the CRC's; a 4-bit counter 0..14 (15 is invalid).
- ``e2e-p2``: AUTOSAR E2E profile 2: CRC-8H2F (poly 0x2F, init 0xFF, xorout 0xFF) over the data
  bytes but the CRC's, then the Data ID ``data_ids[counter]``; a 4-bit counter 0..15.

The CRC field must be a byte-aligned signal of 8 (E2E: 8) or 16 bits; a 16-bit CRC is stored in
its signal's byte order. Check values of the CRC engine (``123456789``): CRC-8/SAE-J1850 0x4B,
CRC-8/AUTOSAR (8H2F) 0xDF, CRC-16/CCITT-FALSE 0x29B1, CRC-16/ARC (reflected) 0xBB3D.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

#: The scheme names a mapping may give.
SCHEMES = ("none", "crc8-sae-j1850", "crc", "e2e-p1", "e2e-p2")
#: How the arbitration ID enters a ``crc`` scheme.
ID_LAYOUTS = ("none", "le16", "be16", "le32", "be32")
DATA_ID_MODES = ("both", "alt", "low", "nibble")


@dataclass(frozen=True)
class CrcModel:
    """A CRC in the Rocksoft model: width 8 or 16, polynomial (without its top bit), initial
    register, final XOR, and whether input bytes and the output are bit-reflected."""

    width: int
    poly: int
    init: int
    xor_out: int
    reflect_in: bool = False
    reflect_out: bool = False

    def __post_init__(self) -> None:
        if self.width not in (8, 16):
            raise ValueError(f"CRC width must be 8 or 16, got {self.width}")
        top = (1 << self.width) - 1
        for name in ("poly", "init", "xor_out"):
            value = getattr(self, name)
            if not 0 <= value <= top:
                raise ValueError(f"CRC {name} 0x{value:X} does not fit in {self.width} bits")

    @functools.cached_property
    def _table(self) -> tuple[int, ...]:
        return _table(self.width, self.poly, self.reflect_in)

    def update(self, register: int, data: bytes | bytearray | memoryview) -> int:
        """Feed ``data`` into ``register`` (the internal register, before the final XOR).

        A reflected CRC keeps its register reflected, so ``init`` is reflected on the way in
        (:meth:`start`) and the result needs no further reflection when ``reflect_out`` too."""
        table = self._table
        if self.width == 8:
            for byte in data:
                register = table[register ^ byte]
        elif self.reflect_in:
            for byte in data:
                register = (register >> 8) ^ table[(register ^ byte) & 0xFF]
        else:
            for byte in data:
                register = ((register << 8) & 0xFFFF) ^ table[((register >> 8) ^ byte) & 0xFF]
        return register

    def start(self) -> int:
        """The register before the first byte."""
        return _reflect(self.init, self.width) if self.reflect_in else self.init

    def finish(self, register: int) -> int:
        """The CRC value of a register after the last byte."""
        if self.reflect_in != self.reflect_out:
            register = _reflect(register, self.width)
        return register ^ self.xor_out

    def __call__(self, data: bytes | bytearray | memoryview) -> int:
        """The CRC of ``data``."""
        return self.finish(self.update(self.start(), data))


def _reflect(value: int, width: int) -> int:
    out = 0
    for _ in range(width):
        out = (out << 1) | (value & 1)
        value >>= 1
    return out


@functools.lru_cache(maxsize=32)
def _table(width: int, poly: int, reflected: bool) -> tuple[int, ...]:
    top = 1 << (width - 1)
    mask = (1 << width) - 1
    table = []
    if reflected:
        rpoly = _reflect(poly, width)
        for byte in range(256):
            crc = byte
            for _ in range(8):
                crc = (crc >> 1) ^ rpoly if crc & 1 else crc >> 1
            table.append(crc)
    else:
        for byte in range(256):
            crc = byte << (width - 8)
            for _ in range(8):
                crc = ((crc << 1) ^ poly) & mask if crc & top else (crc << 1) & mask
            table.append(crc)
    return tuple(table)


#: Catalogued CRCs (reveng's names), for ``preset =`` in a mapping.
PRESETS: dict[str, CrcModel] = {
    "crc-8/sae-j1850": CrcModel(8, 0x1D, 0xFF, 0xFF),
    "crc-8/autosar": CrcModel(8, 0x2F, 0xFF, 0xFF),  # E2E profile 2's CRC-8H2F
    "crc-8/gsm-a": CrcModel(8, 0x1D, 0x00, 0x00),  # what E2E profile 1 computes
    "crc-8/smbus": CrcModel(8, 0x07, 0x00, 0x00),
    "crc-8/maxim-dow": CrcModel(8, 0x31, 0x00, 0x00, True, True),
    "crc-16/ccitt-false": CrcModel(16, 0x1021, 0xFFFF, 0x0000),  # also CRC-16/IBM-3740
    "crc-16/xmodem": CrcModel(16, 0x1021, 0x0000, 0x0000),
    "crc-16/kermit": CrcModel(16, 0x1021, 0x0000, 0x0000, True, True),
    "crc-16/arc": CrcModel(16, 0x8005, 0x0000, 0x0000, True, True),
    "crc-16/modbus": CrcModel(16, 0x8005, 0xFFFF, 0x0000, True, True),
}

SAE_J1850 = PRESETS["crc-8/sae-j1850"]
CRC8_H2F = PRESETS["crc-8/autosar"]
_P01_CRC = PRESETS["crc-8/gsm-a"]


@dataclass(frozen=True)
class Field:
    """Where a byte-aligned field (the CRC) sits: its bytes in the order they are stored."""

    byte_indices: tuple[int, ...]  # most significant first

    @classmethod
    def of_signal(cls, start: int, length: int, big_endian: bool, where: str) -> Field:
        """The field of a DBC signal: ``start`` as cantools gives it (Intel: the LSB's bit;
        Motorola: the MSB's bit, in the DBC's sawtooth numbering).

        Raises:
            ValueError: if the signal is not whole bytes on a byte boundary, 8 or 16 bits.
        """
        aligned = start % 8 == (7 if big_endian else 0)
        if length not in (8, 16) or not aligned:
            raise ValueError(f"{where}: a CRC signal must be 8 or 16 bits on a byte boundary")
        first = start // 8
        n = length // 8
        if big_endian:  # MSB in the first byte
            return cls(tuple(range(first, first + n)))
        return cls(tuple(reversed(range(first, first + n))))

    def write(self, data: bytearray, value: int) -> None:
        for i, index in enumerate(reversed(self.byte_indices)):
            data[index] = (value >> (8 * i)) & 0xFF

    def read(self, data: bytes | bytearray) -> int:
        value = 0
        for index in self.byte_indices:
            value = (value << 8) | data[index]
        return value


class Scheme:
    """No integrity: what every scheme does, doing nothing."""

    name = "none"
    #: An E2E counter the scheme owns (the mapping's name for it), or None.
    counter_signal: str | None = None
    #: The number of values the scheme's counter takes (E2E), or None.
    counter_modulus: int | None = None
    #: E2E: the receiver's MaxDeltaCounter, the largest step between two counters received
    #: that is still in sequence (1: none may be lost; AUTOSAR's MaxDeltaCounterInit).
    max_delta_counter: int = 1

    def seal(self, frame_id: int, data: bytearray, counter: int) -> None:
        """Write the check bytes of ``data`` (the counter is already packed)."""

    def check(self, frame_id: int, data: bytes | bytearray, counter: int) -> str | None:
        """None if ``data`` passes, else what is wrong (for the FrameError)."""
        return None

    def describe(self) -> str:
        return "no integrity check"


class CrcScheme(Scheme):
    """A CRC over chosen data bytes, optionally preceded by the arbitration ID."""

    name = "crc"

    def __init__(self, model: CrcModel, field: Field, covered: Sequence[int], id_layout: str,
                 label: str):
        if id_layout not in ID_LAYOUTS:
            raise ValueError(f"id must be one of {', '.join(ID_LAYOUTS)}, got {id_layout!r}")
        self.model = model
        self.field = field
        self.covered = tuple(covered)
        self.id_layout = id_layout
        self.label = label
        self._contiguous = (
            (self.covered[0], self.covered[-1] + 1)
            if self.covered and self.covered == tuple(range(self.covered[0], self.covered[-1] + 1))
            else None
        )
        self._registers: dict[int, int] = {}

    def _register(self, frame_id: int) -> int:
        register = self._registers.get(frame_id)
        if register is None:
            layout = self.id_layout
            if layout == "none":
                prefix = b""
            else:
                size = 2 if layout.endswith("16") else 4
                order = "little" if layout.startswith("le") else "big"
                prefix = (frame_id & ((1 << (8 * size)) - 1)).to_bytes(size, order)
            register = self._registers[frame_id] = self.model.update(self.model.start(), prefix)
        return register

    def _crc(self, frame_id: int, data: bytes | bytearray) -> int:
        span = self._contiguous
        body = data[span[0]:span[1]] if span else bytes(data[i] for i in self.covered)
        return self.model.finish(self.model.update(self._register(frame_id), body))

    def seal(self, frame_id: int, data: bytearray, counter: int) -> None:
        self.field.write(data, self._crc(frame_id, data))

    def check(self, frame_id: int, data: bytes | bytearray, counter: int) -> str | None:
        expected = self._crc(frame_id, data)
        got = self.field.read(data)
        if got == expected:
            return None
        digits = self.model.width // 4
        where = self.field.byte_indices
        place = (f"CRC byte {where[0]} is" if len(where) == 1
                 else f"CRC bytes {min(where)}-{max(where)} are")
        return (f"{place} 0x{got:0{digits}X}, expected 0x{expected:0{digits}X} "
                f"({self.describe()})")

    def describe(self) -> str:
        covered = self.covered
        span = (f"data bytes {covered[0]}-{covered[-1]}" if self._contiguous and covered
                else f"data bytes {list(covered)}")
        ident = _ID_TEXT[self.id_layout]
        return f"{self.label} over {ident}{span}"


_ID_TEXT = {
    "none": "",
    "le16": "ID low byte, ID high byte, ",
    "be16": "ID high byte, ID low byte, ",
    "le32": "the 4 ID bytes (least significant first), ",
    "be32": "the 4 ID bytes (most significant first), ",
}


class E2EProfile1(Scheme):
    """AUTOSAR E2E profile 1 (E2E_P01): CRC-8 (0x1D, start 0x00, xor 0x00) over the Data ID
    (by ``data_id_mode``) and the data bytes but the CRC's; 4-bit counter 0..14."""

    name = "e2e-p1"
    counter_modulus = 15

    def __init__(self, field: Field, data_length: int, data_id: int, data_id_mode: str,
                 counter_signal: str | None, max_delta_counter: int = 1):
        if field.byte_indices and len(field.byte_indices) != 1:
            raise ValueError("an E2E profile 1 CRC is one byte")
        if data_id_mode not in DATA_ID_MODES:
            raise ValueError(f"data_id_mode must be one of {', '.join(DATA_ID_MODES)}, "
                             f"got {data_id_mode!r}")
        if not 0 <= data_id <= 0xFFFF:
            raise ValueError(f"data_id must be 0 to 0xFFFF, got {data_id}")
        self.field = field
        self.crc_index = field.byte_indices[0]
        self.data_length = data_length
        self.data_id = data_id
        self.mode = data_id_mode
        self.counter_signal = counter_signal
        self.max_delta_counter = max_delta_counter

    def crc(self, data: bytes | bytearray, counter: int) -> int:
        """The E2E_P01 CRC of ``data`` sent with ``counter``."""
        low, high = self.data_id & 0xFF, self.data_id >> 8
        model = _P01_CRC
        register = model.start()
        if self.mode == "both":
            register = model.update(register, bytes((low, high)))
        elif self.mode == "low":
            register = model.update(register, bytes((low,)))
        elif self.mode == "alt":
            register = model.update(register, bytes((high if counter % 2 else low,)))
        else:  # nibble: the high byte counts as 0; its low nibble travels in the data
            register = model.update(register, bytes((low, 0)))
        i = self.crc_index
        register = model.update(register, data[:i])
        register = model.update(register, data[i + 1:self.data_length])
        return model.finish(register)

    def seal(self, frame_id: int, data: bytearray, counter: int) -> None:
        data[self.crc_index] = self.crc(data, counter)

    def check(self, frame_id: int, data: bytes | bytearray, counter: int) -> str | None:
        if counter == 15:
            return "E2E profile 1 counter is 15 (invalid)"
        expected = self.crc(data, counter)
        got = data[self.crc_index]
        if got == expected:
            return None
        return f"CRC is 0x{got:02X}, expected 0x{expected:02X} ({self.describe()})"

    def describe(self) -> str:
        return f"E2E profile 1, Data ID 0x{self.data_id:04X} ({self.mode})"


class E2EProfile2(Scheme):
    """AUTOSAR E2E profile 2 (E2E_P02): CRC-8H2F over the data bytes but the CRC's, then
    ``data_ids[counter]``; 4-bit counter 0..15."""

    name = "e2e-p2"
    counter_modulus = 16

    def __init__(self, field: Field, data_length: int, data_ids: Sequence[int],
                 counter_signal: str | None, max_delta_counter: int = 1):
        if len(field.byte_indices) != 1:
            raise ValueError("an E2E profile 2 CRC is one byte")
        if len(data_ids) != 16 or not all(0 <= d <= 0xFF for d in data_ids):
            raise ValueError("data_ids must be 16 numbers of 0 to 255, one per counter value")
        self.field = field
        self.crc_index = field.byte_indices[0]
        self.data_length = data_length
        self.data_ids = tuple(data_ids)
        self.counter_signal = counter_signal
        self.max_delta_counter = max_delta_counter

    def crc(self, data: bytes | bytearray, counter: int) -> int:
        """The E2E_P02 CRC of ``data`` sent with ``counter``."""
        model = CRC8_H2F
        i = self.crc_index
        register = model.update(model.start(), data[:i])
        register = model.update(register, data[i + 1:self.data_length])
        register = model.update(register, bytes((self.data_ids[counter & 0x0F],)))
        return model.finish(register)

    def seal(self, frame_id: int, data: bytearray, counter: int) -> None:
        data[self.crc_index] = self.crc(data, counter)

    def check(self, frame_id: int, data: bytes | bytearray, counter: int) -> str | None:
        expected = self.crc(data, counter)
        got = data[self.crc_index]
        if got == expected:
            return None
        return f"CRC is 0x{got:02X}, expected 0x{expected:02X} ({self.describe()})"

    def describe(self) -> str:
        return "E2E profile 2 (CRC-8H2F, Data ID list by counter)"
