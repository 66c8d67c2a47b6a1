"""The typed codec: :mod:`hil.protocol.frames` dataclasses <-> ``can.Message``, through cantools.

The DBC is read once with cantools (strict; :func:`load_codec` caches per path) and compiled into
one :class:`_Spec` per message: the frame class, and per field its signal's start bit, width,
sign, scale, offset and range as cantools parsed them. The hot path packs those into one integer
(``int.to_bytes``) with cantools' own scaling rules. That way one encode or decode, with its range
checks, CRC, ``can.Message`` and dataclass, costs about what ``cantools.Message.encode`` alone
costs (2-4 us here; ``bench/bench_codec.py`` measures it), and the tests check bit for bit that
both give the same bytes and values. Nothing about the layout is written here: change the DBC and
the codec follows.
"""

from __future__ import annotations

import functools
import math
import operator
import re
import typing
from dataclasses import dataclass, fields
from enum import IntEnum
from pathlib import Path

import can
import cantools

from hil.errors import ConfigError, ProtocolError
from hil.files import read_text
from hil.paths import dbc_path
from hil.protocol.crc import XOR_OUT, crc8_update, id_register
from hil.protocol.frames import ENUMS, FRAME_TYPES, Frame

#: The kinds of :class:`FrameError`.
KINDS = ("unknown_id", "length", "crc", "range")

#: Every frame of the protocol has eight data bytes; byte 7 is the CRC.
FRAME_LENGTH = 8
CRC_SIGNAL = "CRC"

_FLOAT, _INT, _BOOL, _ENUM = "float", "int", "bool", "enum"


class FrameError(ProtocolError):
    """A frame was rejected, or a value cannot be encoded.

    Attributes:
        kind: one of ``"unknown_id"``, ``"length"``, ``"crc"``, ``"range"``.
        frame_id: the arbitration ID, if there is one.
        frame_name: the DBC message name, if the ID is known.
    """

    def __init__(
        self, kind: str, message: str, *, frame_id: int | None = None, frame_name: str | None = None
    ):
        self.kind = kind
        self.frame_id = frame_id
        self.frame_name = frame_name
        super().__init__(message)


def signal_to_field(signal_name: str) -> str:
    """The dataclass field of a DBC signal: ``MotorsRunning`` -> ``motors_running``."""
    return re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", signal_name).lower()


@dataclass(frozen=True, slots=True)
class _Field:
    name: str
    signal: str
    kind: str
    low: float  # physical range, from the DBC
    high: float
    unit: str
    members: dict[int, IntEnum] | None  # value -> enum member, for enums only
    start: int  # little-endian start bit (the LSB)
    length: int
    mask: int
    signed: bool
    scale: float
    offset: float
    raw_low: int  # the physical range in raw units
    raw_high: int


@dataclass(slots=True)
class _Spec:
    name: str
    frame_id: int
    cls: type
    message: cantools.database.can.Message
    fields: tuple[_Field, ...]
    crc_register: int
    cycle_time_s: float | None
    label: str  # "LoadCell (0x100)"


def _kind_of(signal, enum: type[IntEnum] | None) -> str:
    if enum is not None:
        return _ENUM
    if signal.is_float or signal.scale != 1 or signal.offset != 0:
        return _FLOAT
    if signal.length == 1 and not signal.is_signed:
        return _BOOL
    return _INT


_ANNOTATION_OF_KIND = {_FLOAT: float, _INT: int, _BOOL: bool}


def _compile(db: cantools.database.can.Database, path: Path) -> dict[type, _Spec]:
    specs: dict[type, _Spec] = {}
    for cls, name in FRAME_TYPES.items():
        where = f"{path}: message {name}"
        try:
            message = db.get_message_by_name(name)
        except KeyError:
            raise ProtocolError(f"{where}: missing from the DBC") from None
        if message.is_extended_frame or message.length != FRAME_LENGTH:
            raise ProtocolError(f"{where}: must be a standard-ID frame of {FRAME_LENGTH} bytes")
        crc = next((s for s in message.signals if s.name == CRC_SIGNAL), None)
        if crc is None or crc.start != 56 or crc.length != 8 or crc.byte_order != "little_endian":
            raise ProtocolError(f"{where}: needs a signal CRC in byte 7 (start bit 56, 8 bits)")
        hints = typing.get_type_hints(cls)
        wanted = {f.name for f in fields(cls)}
        compiled = []
        for signal in message.signals:
            if signal.name == CRC_SIGNAL:
                continue
            field = signal_to_field(signal.name)
            if field not in wanted:
                raise ProtocolError(
                    f"{where}: signal {signal.name} has no field {cls.__name__}.{field}"
                )
            wanted.discard(field)
            enum = ENUMS.get((name, signal.name))
            kind = _kind_of(signal, enum)
            members = None
            if enum is not None:
                choices = {int(k): str(v) for k, v in (signal.choices or {}).items()}
                if choices != {m.value: m.name for m in enum}:
                    raise ProtocolError(
                        f"{where}: value table of {signal.name} {choices} does not match "
                        f"{enum.__name__} {[f'{m.value}={m.name}' for m in enum]}"
                    )
                members = {m.value: m for m in enum}
            elif hints[field] is not _ANNOTATION_OF_KIND[kind]:
                raise ProtocolError(
                    f"{where}: signal {signal.name} is {kind}, but {cls.__name__}.{field} is "
                    f"annotated {hints[field]}"
                )
            compiled.append(_compile_field(signal, field, kind, members, where))
        if wanted:
            raise ProtocolError(f"{where}: no signal for field(s) {sorted(wanted)}")
        cycle = message.cycle_time
        specs[cls] = _Spec(
            name=name,
            frame_id=message.frame_id,
            cls=cls,
            message=message,
            fields=tuple(compiled),
            crc_register=id_register(message.frame_id),
            cycle_time_s=cycle / 1000.0 if cycle else None,
            label=f"{name} (0x{message.frame_id:03X})",
        )
    return specs


def _compile_field(signal, field: str, kind: str, members, where: str) -> _Field:
    if signal.byte_order != "little_endian" or signal.is_float or signal.is_multiplexer:
        raise ProtocolError(f"{where}: signal {signal.name} must be a little-endian integer signal")
    if signal.start + signal.length > 56:
        raise ProtocolError(f"{where}: signal {signal.name} overlaps the CRC in byte 7")
    bits = signal.length
    if signal.is_signed:
        width_low, width_high = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    else:
        width_low, width_high = 0, (1 << bits) - 1
    scale, offset = signal.scale, signal.offset
    low = signal.minimum if signal.minimum is not None else width_low * scale + offset
    high = signal.maximum if signal.maximum is not None else width_high * scale + offset
    raw_low = math.ceil(round((low - offset) / scale, 6))
    raw_high = math.floor(round((high - offset) / scale, 6))
    if raw_low < width_low or raw_high > width_high:
        raise ProtocolError(
            f"{where}: range [{low:g}|{high:g}] of {signal.name} does not fit in {bits} bits"
        )
    return _Field(
        name=field,
        signal=signal.name,
        kind=kind,
        low=low,
        high=high,
        unit=signal.unit or "",
        members=members,
        start=signal.start,
        length=bits,
        mask=(1 << bits) - 1,
        signed=signal.is_signed,
        scale=scale,
        offset=offset,
        raw_low=raw_low,
        raw_high=raw_high,
    )


def _describe_range(field: _Field) -> str:
    if field.members is not None:
        return "{" + ", ".join(f"{v}: {m.name}" for v, m in field.members.items()) + "}"
    unit = f" {field.unit}" if field.unit else ""
    return f"[{field.low:g}, {field.high:g}]{unit}"


class Codec:
    """Encode and decode the frames of one DBC. Get one with :func:`load_codec`.

    >>> from hil.protocol import LoadCell, load_codec
    >>> codec = load_codec()
    >>> msg = codec.encode(LoadCell(force_lbf=12.34, counter=7))
    >>> hex(msg.arbitration_id), len(msg.data)
    ('0x100', 8)
    >>> codec.decode(msg)
    LoadCell(force_lbf=12.34, counter=7, saturated=False, sensor_fault=False, motors_running=False)
    """

    def __init__(self, database: cantools.database.can.Database, path: Path):
        self.database = database
        self.path = path
        self._by_type = _compile(database, path)
        self._by_id = {spec.frame_id: spec for spec in self._by_type.values()}
        self._known = ", ".join(f"0x{s.frame_id:03X} {s.name}" for s in self._by_id.values())

    # --- lookups (not the hot path) -------------------------------------------------------

    def frame_id(self, frame_type: type) -> int:
        """The arbitration ID of a frame class."""
        return self._spec_of(frame_type).frame_id

    def frame_type(self, arbitration_id: int) -> type | None:
        """The frame class for an arbitration ID, or None if the DBC does not know it."""
        spec = self._by_id.get(arbitration_id)
        return spec.cls if spec else None

    def cycle_time_s(self, frame_type: type) -> float | None:
        """The ``GenMsgCycleTime`` of a frame class in seconds (None for event frames)."""
        return self._spec_of(frame_type).cycle_time_s

    def message(self, frame_type: type) -> cantools.database.can.Message:
        """The cantools ``Message`` of a frame class, for tools and cross-checks."""
        return self._spec_of(frame_type).message

    def field_range(self, frame_type: type, field: str) -> tuple[float, float]:
        """The DBC ``[minimum|maximum]`` of a field, in its physical unit."""
        for f in self._spec_of(frame_type).fields:
            if f.name == field:
                return f.low, f.high
        raise KeyError(f"{frame_type.__name__} has no field {field!r}")

    def _spec_of(self, frame_type: type) -> _Spec:
        try:
            return self._by_type[frame_type]
        except KeyError:
            raise TypeError(f"not a frame of {self.path.name}: {frame_type!r}") from None

    # --- the hot path -----------------------------------------------------------------------

    def encode(self, frame: Frame) -> can.Message:
        """The ``can.Message`` of a typed frame, with its CRC in byte 7.

        Raises:
            FrameError: kind ``"range"`` if a value is outside its signal's range or value table.
            TypeError: if ``frame`` is not one of the protocol's frame classes.
        """
        spec = self._by_type.get(type(frame))
        if spec is None:
            raise TypeError(f"not a frame of {self.path.name}: {frame!r}")
        word = 0
        for f in spec.fields:
            value = getattr(frame, f.name)
            kind = f.kind
            if kind is _BOOL:
                raw = 1 if value else 0
            elif kind is _FLOAT:
                if not f.low <= value <= f.high:  # also rejects NaN
                    raise self._encode_range_error(spec, f, value)
                # cantools' rule (LinearConversion.numeric_scaled_to_raw)
                raw = round((float(value) - f.offset) / f.scale)
            else:
                if type(value) is not int and not isinstance(value, IntEnum):
                    try:
                        value = operator.index(value)
                    except TypeError:
                        raise self._encode_range_error(spec, f, value) from None
                if (f.members is not None and value not in f.members) or not (
                    f.low <= value <= f.high
                ):
                    raise self._encode_range_error(spec, f, value)
                raw = int(value)
            word |= (raw & f.mask) << f.start
        body = word.to_bytes(7, "little")
        data = bytearray(body)
        data.append(crc8_update(spec.crc_register, body) ^ XOR_OUT)
        return can.Message(
            arbitration_id=spec.frame_id, is_extended_id=False, dlc=FRAME_LENGTH, data=data
        )

    def decode(self, msg: can.Message) -> Frame:
        """The typed frame of a ``can.Message``.

        Raises:
            FrameError: kind ``"unknown_id"`` (ID not in the DBC, extended ID, error frame),
                ``"length"`` (DLC not 8, remote or CAN FD frame), ``"crc"`` (byte 7 does not
                match) or ``"range"`` (a value outside its range or value table). The message
                names the frame and what was expected.
        """
        frame_id = msg.arbitration_id
        spec = self._by_id.get(frame_id)
        if spec is None or msg.is_extended_id or msg.is_error_frame:
            raise self._unknown_error(msg)
        data = msg.data
        if len(data) != FRAME_LENGTH or msg.is_remote_frame or msg.is_fd:
            raise self._length_error(spec, msg)
        expected = crc8_update(spec.crc_register, data[:7]) ^ XOR_OUT
        if data[7] != expected:
            raise FrameError(
                "crc",
                f"{spec.label}: CRC byte 7 is 0x{data[7]:02X}, expected 0x{expected:02X} "
                f"(CRC-8/SAE-J1850 over ID low byte, ID high byte, data bytes 0-6); "
                f"data {bytes(data).hex(' ')}",
                frame_id=frame_id,
                frame_name=spec.name,
            )
        word = int.from_bytes(data, "little")
        kwargs = {}
        for f in spec.fields:
            raw = (word >> f.start) & f.mask
            if f.signed and raw >> (f.length - 1):
                raw -= 1 << f.length
            kind = f.kind
            if kind is _BOOL:
                value = raw == 1
            elif kind is _ENUM:
                value = f.members.get(raw)
                if value is None:
                    raise self._decode_range_error(spec, f, raw)
            elif not f.raw_low <= raw <= f.raw_high:
                raise self._decode_range_error(spec, f, raw * f.scale + f.offset)
            elif kind is _FLOAT:
                value = raw * f.scale + f.offset  # cantools' raw_to_scaled
            else:
                value = raw
            kwargs[f.name] = value
        return spec.cls(**kwargs)

    # --- error messages (off the hot path) --------------------------------------------------

    def _unknown_error(self, msg: can.Message) -> FrameError:
        what = "error frame" if msg.is_error_frame else f"ID 0x{msg.arbitration_id:03X}"
        if msg.is_extended_id and not msg.is_error_frame:
            what = f"extended ID 0x{msg.arbitration_id:08X}"
        return FrameError(
            "unknown_id",
            f"{what} (DLC {msg.dlc}) is not a frame of {self.path.name}; it has standard IDs "
            f"{self._known}",
            frame_id=msg.arbitration_id,
        )

    @staticmethod
    def _length_error(spec: _Spec, msg: can.Message) -> FrameError:
        if msg.is_remote_frame:
            got = "a remote frame (no data)"
        elif msg.is_fd:
            got = f"a CAN FD frame of {len(msg.data)} bytes"
        else:
            got = f"{len(msg.data)} data bytes"
        return FrameError(
            "length",
            f"{spec.label}: {got}, expected a classic data frame of {FRAME_LENGTH} bytes",
            frame_id=spec.frame_id,
            frame_name=spec.name,
        )

    @staticmethod
    def _encode_range_error(spec: _Spec, f: _Field, value: object) -> FrameError:
        return FrameError(
            "range",
            f"{spec.label}: cannot encode {f.name} = {value!r}; signal {f.signal} takes "
            f"{_describe_range(f)}",
            frame_id=spec.frame_id,
            frame_name=spec.name,
        )

    @staticmethod
    def _decode_range_error(spec: _Spec, f: _Field, value: object) -> FrameError:
        return FrameError(
            "range",
            f"{spec.label}: signal {f.signal} = {value!r} is outside {_describe_range(f)}",
            frame_id=spec.frame_id,
            frame_name=spec.name,
        )


@functools.lru_cache(maxsize=8)
def _load(path: Path) -> Codec:
    try:
        text = read_text(path, "a DBC file")
    except ConfigError as error:
        raise ProtocolError(str(error)) from None
    try:
        db = cantools.database.load_string(text, database_format="dbc", strict=True)
    except Exception as error:  # cantools raises several parse error types
        raise ProtocolError(f"{path}: cannot load the DBC: {error}") from error
    return Codec(db, path)


def load_codec(path: str | Path | None = None) -> Codec:
    """The codec of a DBC (default :func:`hil.paths.dbc_path`), loaded and compiled once per path.

    Raises:
        ProtocolError: if the file is missing, does not parse with cantools (strict), or does not
            match the frame classes of :mod:`hil.protocol.frames`.
    """
    resolved = Path(path).resolve() if path is not None else dbc_path().resolve()
    return _load(resolved)
