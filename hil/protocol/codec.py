"""The typed codec: :mod:`hil.protocol.frames` dataclasses <-> ``can.Message``, over any DBC.

A DBC is read once with cantools (strict) and a mapping (:mod:`hil.protocol.mapping`, default
``fixtures/vbs.toml`` over ``fixtures/vbs.dbc``) says which message and signals play each of the
bench's roles and which integrity scheme (:mod:`hil.protocol.integrity`) protects each message.
:func:`load_codec` caches the compiled codec per (DBC, mapping).

Every message the mapping maps is compiled into straight-line code of its own
(:mod:`hil.protocol.straight`) when it can be: not multiplexed, integer signals (Intel or
Motorola), the DBC's length. That code takes the common case only; anything else (a value out of
range, a CRC that fails, a length the DBC does not give) goes to the general path, which is the
reference and raises every error. The general path packs in one of two ways, per message:

- a hand-written packer for Intel, non-multiplexed integer signals: every raw value shifted into
  one integer, ``int.to_bytes``;
- cantools' ``Message.encode``/``decode`` (raw values, ``scaling=False``) for everything else:
  Motorola byte order, multiplexed messages (the multiplexer set to the page the mapped
  signals are on), float signals, any length, CAN FD.

``force_cantools`` (for the cross-checks) puts every message through cantools and no message
through straight-line code. ``bench/bench_codec.py`` measures the three side by side in one run.

Raw values are computed here either way, with cantools' own scaling rules, so every path gives
the same bytes; ``tests/protocol`` checks bit for bit that they agree over every message of
every DBC in the tests (``test_straight.py``: bytes, frames, errors and E2E counter state).
Nothing about a layout is written here: change the DBC or the mapping and the codec follows.
"""

from __future__ import annotations

import copy
import functools
import math
import operator
from dataclasses import MISSING, dataclass, fields
from pathlib import Path
from typing import Any

import can
import cantools

from hil.errors import ConfigError, ProtocolError
from hil.files import read_text
from hil.paths import dbc_path, mapping_path
from hil.protocol import mapping as mapping_mod
from hil.protocol import straight
from hil.protocol.frames import ControllerState, Frame, LoadCell, Setpoint, ValveCmd
from hil.protocol.mapping import (
    BOOL,
    COUNTER,
    ENUM,
    FORCE,
    INT,
    MessageMap,
    ProtocolMap,
    counter_modulus,
    is_fast,
)

#: The kinds of :class:`FrameError`. ``"counter"`` only from a bus end's codec
#: (:meth:`Codec.endpoint`): an E2E counter out of sequence.
KINDS = ("unknown_id", "length", "crc", "range", "counter")

#: Classic CAN's longest frame; ``fixtures/vbs.dbc``'s frames all have it.
FRAME_LENGTH = 8
CRC_SIGNAL = "CRC"

_FLOAT, _INT, _BOOL, _ENUM, _COMMAND = "float", "int", "bool", "enum", "command"
_KIND = {FORCE: _FLOAT, BOOL: _BOOL, INT: _INT, COUNTER: _INT, ENUM: _ENUM}
#: CAN FD data lengths (the DLC codes 9-15 stand for these).
_FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)

#: What a decoded frame holds for a role the mapping leaves out (and has no dataclass default).
_UNMAPPED: dict[type, dict[str, Any]] = {
    LoadCell: {"counter": None},
    ValveCmd: {"mode": None, "echo_counter": None, "estimate_lbf": math.nan},
    Setpoint: {"deadband_lbf": None},
}


class FrameError(ProtocolError):
    """A frame was rejected, or a value cannot be encoded.

    Attributes:
        kind: one of ``"unknown_id"``, ``"length"``, ``"crc"``, ``"range"``, ``"counter"``.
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
    import re

    return re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", signal_name).lower()


def _fd_length(n: int) -> int:
    return next(length for length in _FD_LENGTHS if length >= n)


@dataclass(frozen=True, slots=True)
class _Field:
    name: str  # the frame field (the valve command: "")
    signal: str
    kind: str
    index: int  # position in the spec's signal list
    low: float  # physical range in the bench's unit (lbf for a force)
    high: float
    unit: str
    to_raw: dict | None  # enum member -> raw; the command: (fill, vent) -> raw
    from_raw: dict | None
    scale: float  # raw -> the bench's unit: raw * scale + offset (lbf per unit folded in)
    offset: float
    raw_low: int
    raw_high: int
    width_low: float = -math.inf  # what the signal's bits can carry at all
    width_high: float = math.inf


class _Packer:
    """Signals (by index) -> bytes and back, by cantools."""

    def __init__(self, message, names: list[str], constants: dict[str, int]):
        self.message = message
        self.names = names
        self.length = message.length
        # cantools wants every signal of the selected multiplexer page.
        self._base = {s.name: 0 for s in message.signals}
        self._base.update(constants)
        self._constants = constants

    def pack(self, raws: list) -> bytearray:
        values = dict(self._base)
        for name, raw in zip(self.names, raws, strict=True):
            values[name] = raw
        data = self.message.encode(values, scaling=False, padding=False, strict=False)
        return bytearray(data)

    def unpack(self, data: bytes | bytearray) -> list | None:
        try:
            decoded = self.message.decode(bytes(data[:self.length]), decode_choices=False,
                                          scaling=False)
        except Exception:  # cantools raises DecodeError (and others) for what it cannot read
            return None  # a multiplexer value the DBC does not know: not the page mapped
        for name, value in self._constants.items():
            if decoded.get(name) != value:
                return None  # another multiplexer page of the message
        try:
            return [decoded[name] for name in self.names]
        except KeyError:
            return None


class _FastPacker:
    """Intel integer signals, not multiplexed: one integer, shifted and masked."""

    def __init__(self, message, names: list[str]):
        by_name = {s.name: s for s in message.signals}
        self.length = message.length
        self.slots = tuple(
            (by_name[n].start, (1 << by_name[n].length) - 1, by_name[n].length,
             by_name[n].is_signed) for n in names)
        self._pack_slots = tuple((start, mask) for start, mask, _, _ in self.slots)

    def pack(self, raws: list) -> bytearray:
        word = 0
        # Not strict: the codec builds ``raws`` one per signal (a strict zip costs 15 % here).
        for (start, mask), raw in zip(self._pack_slots, raws, strict=False):
            word |= (raw & mask) << start
        return bytearray(word.to_bytes(self.length, "little"))

    def unpack(self, data: bytes | bytearray) -> list:
        word = int.from_bytes(data, "little")
        out = []
        for start, mask, length, signed in self.slots:
            raw = (word >> start) & mask
            if signed and raw >> (length - 1):
                raw -= 1 << length
            out.append(raw)
        return out


@dataclass(slots=True)
class _Spec:
    name: str
    frame_id: int
    extended: bool
    cls: type
    message: Any
    fields: tuple[_Field, ...]
    packer: Any
    scheme: Any
    counter_index: int | None  # the signal whose value the scheme sees as the counter
    own_counter_index: int | None  # an E2E counter no role carries: each sender counts it
    own_counter_modulus: int
    own_counter_signal: str | None
    max_delta: int  # the E2E receiver's MaxDeltaCounter for the own counter
    n_signals: int
    defaults: dict[str, Any]
    cycle_time_s: float | None
    label: str  # "LoadCell (0x100)"
    length: int  # bytes on the bus
    is_fd: bool
    brs: bool
    fast: bool
    signal_names: tuple[str, ...] = ()  # every signal packed, in ``raws`` order
    field_order: tuple[str, ...] = ()  # the frame class's fields, in its __init__ order
    slot: int = 0  # index into a bus end's transmit and receive counter lists


def _describe_range(field: _Field) -> str:
    if field.kind is _COMMAND:
        return "{" + ", ".join(f"{v}: fill={f} vent={w}" for (f, w), v in field.to_raw.items()
                               ) + "}"
    if field.to_raw is not None:
        return "{" + ", ".join(f"{v}: {m.name}" for m, v in field.to_raw.items()) + "}"
    unit = f" {field.unit}" if field.unit else ""
    return f"[{field.low:g}, {field.high:g}]{unit}"


def _compile_field(bound, index: int, where: str, *, command: bool = False) -> _Field:
    signal = bound.signal
    kind = _COMMAND if command else _KIND[bound.role.kind]
    bits = signal.length
    if signal.is_float:
        width_low, width_high = -math.inf, math.inf
    elif signal.is_signed:
        width_low, width_high = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    else:
        width_low, width_high = 0, (1 << bits) - 1
    factor = bound.lbf_per_unit
    scale, offset = signal.scale, signal.offset
    low = signal.minimum if signal.minimum is not None else width_low * scale + offset
    high = signal.maximum if signal.maximum is not None else width_high * scale + offset
    if signal.is_float:
        raw_low, raw_high = -math.inf, math.inf
    else:
        raw_low = math.ceil(round((low - offset) / scale, 6))
        raw_high = math.floor(round((high - offset) / scale, 6))
        if raw_low < width_low or raw_high > width_high:
            raise ProtocolError(
                f"{where}: range [{low:g}|{high:g}] of {signal.name} does not fit in {bits} bits")
    to_raw = from_raw = None
    if bound.values is not None:
        to_raw = dict(bound.values)
        from_raw = {raw: key for key, raw in to_raw.items()}
    return _Field(
        name="" if command else bound.role.field,
        signal=signal.name,
        kind=kind,
        index=index,
        low=low * factor,
        high=high * factor,
        unit="lbf" if kind is _FLOAT else (signal.unit or ""),
        to_raw=to_raw,
        from_raw=from_raw,
        scale=scale * factor,
        offset=offset * factor,
        raw_low=raw_low,
        raw_high=raw_high,
        width_low=width_low,
        width_high=width_high,
    )


def _mux_constants(message, names: list[str], where: str) -> dict[str, int]:
    """The multiplexer values that put every one of ``names`` on the page encoded."""
    constants: dict[str, int] = {}
    by_name = {s.name: s for s in message.signals}
    pending = list(names)
    while pending:
        signal = by_name[pending.pop()]
        if signal.multiplexer_signal is None:
            continue
        value = signal.multiplexer_ids[0]
        if constants.get(signal.multiplexer_signal, value) != value:
            raise ProtocolError(f"{where}: the mapped signals are on different pages of "
                                f"multiplexer {signal.multiplexer_signal}")
        constants[signal.multiplexer_signal] = value
        pending.append(signal.multiplexer_signal)
    return constants


def _compile(mm: MessageMap, where: str, force_cantools: bool) -> _Spec:
    message = mm.message
    bound = list(mm.roles)
    names = [b.signal.name for b in bound]
    fields_: list[_Field] = [_compile_field(b, i, where) for i, b in enumerate(bound)]
    if mm.command is not None:
        fields_.append(_compile_field(mm.command, len(names), where, command=True))
        names.append(mm.command.signal.name)
    counter_index = next((f.index for f in fields_ if f.name == "counter"), None)
    own_counter_index = None
    own_modulus = 1
    scheme = mm.scheme
    for owned in mm.scheme_signals:
        if owned in names:
            continue
        names.append(owned)
        if owned == scheme.counter_signal:
            own_counter_index = len(names) - 1
            own_modulus = scheme.counter_modulus or 16
    if scheme.counter_signal is not None and scheme.counter_signal in names:
        counter_index = names.index(scheme.counter_signal)
    fast = is_fast(message) and not force_cantools
    if fast:
        packer: Any = _FastPacker(message, names)
    else:
        packer = _Packer(message, names, _mux_constants(message, names, where))
    defaults: dict[str, Any] = {}
    mapped = {f.name for f in fields_} | ({"fill", "vent"} if mm.command is not None else set())
    for f in fields(mm.frame):
        if f.name in mapped:
            continue
        if f.name in _UNMAPPED.get(mm.frame, {}):
            defaults[f.name] = _UNMAPPED[mm.frame][f.name]
        elif f.default is not MISSING:
            defaults[f.name] = f.default
        elif f.name == "state":
            defaults[f.name] = ControllerState.RUN
        else:  # pragma: no cover - every required field is mapped or in _UNMAPPED
            raise ProtocolError(f"{where}: field {f.name} has no signal and no default")
    cycle = message.cycle_time
    ident = (f"0x{message.frame_id:08X}" if message.is_extended_frame
             else f"0x{message.frame_id:03X}")
    is_fd = bool(message.is_fd) or message.length > FRAME_LENGTH
    return _Spec(
        name=message.name,
        frame_id=message.frame_id,
        extended=bool(message.is_extended_frame),
        cls=mm.frame,
        message=message,
        fields=tuple(fields_),
        packer=packer,
        scheme=scheme,
        counter_index=counter_index,
        own_counter_index=own_counter_index,
        own_counter_modulus=own_modulus,
        own_counter_signal=scheme.counter_signal if own_counter_index is not None else None,
        max_delta=getattr(scheme, "max_delta_counter", 1),
        n_signals=len(names),
        defaults=defaults,
        cycle_time_s=cycle / 1000.0 if cycle else None,
        label=f"{message.name} ({ident})",
        length=_fd_length(message.length) if is_fd else message.length,
        is_fd=is_fd,
        brs=is_fd,
        fast=fast,
        signal_names=tuple(names),
        field_order=tuple(f.name for f in fields(mm.frame)),
    )


class Codec:
    """Encode and decode the bench's frames on one DBC through one mapping. Get one with
    :func:`load_codec`.

    >>> from hil.protocol import LoadCell, load_codec
    >>> codec = load_codec()
    >>> msg = codec.encode(LoadCell(force_lbf=12.34, counter=7))
    >>> hex(msg.arbitration_id), len(msg.data)
    ('0x100', 8)
    >>> codec.decode(msg)
    LoadCell(force_lbf=12.34, counter=7, saturated=False, sensor_fault=False, motors_running=False)
    """

    def __init__(self, database: cantools.database.can.Database, path: Path,
                 protocol: ProtocolMap, *, force_cantools: bool = False):
        self.database = database
        self.path = path
        self.protocol = protocol
        self.mapping_path = protocol.path
        self._by_type: dict[type, _Spec] = {}
        for frame, mm in protocol.messages.items():
            where = f"{path}: message {mm.message.name}"
            self._by_type[frame] = _compile(mm, where, force_cantools)
        self._by_key = {(s.frame_id, s.extended): s for s in self._by_type.values()}
        specs = sorted(self._by_type.values(), key=lambda s: (s.extended, s.frame_id))
        listing = ", ".join(
            f"0x{s.frame_id:08X} {s.name} (extended)" if s.extended else
            f"0x{s.frame_id:03X} {s.name}" for s in specs)
        kind = "IDs" if any(s.extended for s in specs) else "standard IDs"
        self._known = f"{kind} {listing}"
        for slot, spec in enumerate(self._by_type.values()):
            spec.slot = slot
        # Straight-line code per message (hil.protocol.straight), but for the reference codec.
        self._encoders: dict[type, Any] = {}
        self._decoders: dict[tuple[int, bool], Any] = {}
        self._straight: set[type] = set()
        for frame, spec in self._by_type.items():
            if force_cantools or not straight.eligible(spec):
                continue
            encoder, decoder = straight.compile_spec(spec, _counter_error, _out_of_sequence)
            self._encoders[frame] = encoder
            self._decoders[(spec.frame_id, spec.extended)] = decoder
            self._straight.add(frame)
        # A bus end's own state (endpoint()); None in the shared codec, which keeps none.
        self._tx: list[int] | None = None
        self._rx: list[int | None] | None = None

    def endpoint(self) -> Codec:
        """This codec for one end of the bus (one node), with state of its own.

        An E2E counter that no role of the mapping carries is the sender's: each endpoint
        counts its own, +1 per frame it encodes, as each ECU's E2E library keeps its own
        protect state. Its decode checks a received frame's own E2E counter as an AUTOSAR
        E2E receiver does: a step of 1 to ``max_delta_counter`` is in sequence, 0 is a
        repetition and more a wrong sequence, both a :class:`FrameError` of kind
        ``"counter"`` (the next frame is judged against the rejected one's counter, so one
        out-of-sequence frame costs one frame). The first frame of a type, and the first
        after :meth:`resync`, is taken whatever its counter.

        The codec :func:`load_codec` returns is shared (cached) and keeps no such state: it
        refuses to encode a frame with an own counter and checks no sequence on decode.
        """
        end = copy.copy(self)
        end._tx = [0] * len(self._by_type)
        end._rx = [None] * len(self._by_type)
        return end

    def resync(self) -> None:
        """Take the next frame of every type whatever its own E2E counter (a receiver after
        a silence: a new sender may start again from any counter)."""
        if self._rx is not None:
            self._rx = [None] * len(self._rx)

    def wire_counter(self, msg: can.Message) -> int | None:
        """The counter ``msg`` carries as its frame's counter (the role's, or the E2E scheme's
        own), or None if its frame has none or ``msg`` is not a mapped frame. Not checked."""
        spec = self._by_key.get((msg.arbitration_id, msg.is_extended_id))
        if spec is None or spec.counter_index is None or len(msg.data) != spec.length:
            return None
        raws = spec.packer.unpack(msg.data)
        return None if raws is None else raws[spec.counter_index]

    # --- lookups (not the hot path) -------------------------------------------------------

    @property
    def reply_contract(self) -> str:
        """``echo``, ``any`` or ``event`` (the mapping's ``[contract] reply``)."""
        return self.protocol.reply

    def has(self, frame_type: type, field: str | None = None) -> bool:
        """Whether the mapping maps ``frame_type`` (and, with ``field``, that role of it)."""
        return self.protocol.has(frame_type, field)

    def frame_id(self, frame_type: type) -> int:
        """The arbitration ID of a frame class."""
        return self._spec_of(frame_type).frame_id

    def is_extended(self, frame_type: type) -> bool:
        """Whether a frame class goes out with a 29-bit ID."""
        return self._spec_of(frame_type).extended

    def frame_key(self, frame_type: type) -> tuple[int, bool]:
        """(arbitration ID, is extended): what tells a frame on the bus."""
        spec = self._spec_of(frame_type)
        return spec.frame_id, spec.extended

    def frame_type(self, arbitration_id: int, is_extended_id: bool | None = None) -> type | None:
        """The frame class for an arbitration ID, or None if the mapping has none; without
        ``is_extended_id`` a standard ID is looked up first, then an extended one."""
        if is_extended_id is None:
            spec = self._by_key.get((arbitration_id, False)) or self._by_key.get(
                (arbitration_id, True))
        else:
            spec = self._by_key.get((arbitration_id, is_extended_id))
        return spec.cls if spec else None

    def cycle_time_s(self, frame_type: type) -> float | None:
        """The ``GenMsgCycleTime`` of a frame class in seconds (None for event frames)."""
        return self._spec_of(frame_type).cycle_time_s

    def has_counter(self, frame_type: type = LoadCell) -> bool:
        """Whether ``frame_type``'s frames carry a counter on the wire: a role's, or an E2E
        scheme's own (read with :meth:`wire_counter`)."""
        return self._spec_of(frame_type).counter_index is not None

    def counter_max_delta(self, frame_type: type = LoadCell) -> int:
        """The longest step between two counters a receiver keeping the contract takes: the
        E2E scheme's ``max_delta_counter`` for a counter the scheme owns (an endpoint checks
        it), else 1 (a role's counter: docs/protocol.md, rule 4)."""
        spec = self._spec_of(frame_type)
        return spec.max_delta if spec.own_counter_index is not None else 1

    def counter_modulus(self, frame_type: type = LoadCell) -> int:
        """How many values the frame's counter takes (256 for 8 bits, 15 for E2E profile 1);
        1 when the frame has no counter."""
        spec = self._spec_of(frame_type)
        if spec.counter_index is None:
            return 1
        mm = self.protocol.messages[frame_type]
        name = (mm.scheme.counter_signal if mm.scheme.counter_signal
                else next(f.signal for f in spec.fields if f.name == "counter"))
        signal = mm.message.get_signal_by_name(name)
        return counter_modulus(signal, mm.scheme)

    def message(self, frame_type: type) -> cantools.database.can.Message:
        """The cantools ``Message`` of a frame class, for tools and cross-checks."""
        return self._spec_of(frame_type).message

    def field_range(self, frame_type: type, field: str) -> tuple[float, float]:
        """The DBC ``[minimum|maximum]`` of a field, in the bench's unit (lbf for a force)."""
        for f in self._spec_of(frame_type).fields:
            if f.name == field:
                return f.low, f.high
        raise KeyError(f"{frame_type.__name__} has no field {field!r} in this mapping")

    def signal_of(self, frame_type: type, field: str) -> str:
        """The name of the DBC signal that carries a field."""
        for f in self._spec_of(frame_type).fields:
            if f.name == field:
                return f.signal
        raise KeyError(f"{frame_type.__name__} has no field {field!r} in this mapping")

    def field_resolution(self, frame_type: type, field: str) -> float:
        """One raw step of a field's signal, in the bench's unit (0.01 for ``Deadband_lbf``)."""
        for f in self._spec_of(frame_type).fields:
            if f.name == field:
                return abs(f.scale)
        raise KeyError(f"{frame_type.__name__} has no field {field!r} in this mapping")

    def uses_fast_path(self, frame_type: type) -> bool:
        """Whether straight-line code (:mod:`hil.protocol.straight`) serves ``frame_type``
        (else the general path, through cantools or the hand-written packer)."""
        self._spec_of(frame_type)
        return frame_type in self._straight

    def _spec_of(self, frame_type: type) -> _Spec:
        try:
            return self._by_type[frame_type]
        except KeyError:
            raise TypeError(f"not a frame of {self.path.name} (or not mapped): "
                            f"{frame_type!r}") from None

    # --- the hot path -----------------------------------------------------------------------

    def encode(self, frame: Frame, *, beyond_range: bool = False) -> can.Message:
        """The ``can.Message`` of a typed frame, its integrity bytes filled in. Fields the
        mapping gives no signal are left out.

        ``beyond_range`` (fault injection only): a number outside its signal's range is packed
        as the raw value its scale gives, clipped to what the signal's bits can carry, instead
        of refused; the integrity bytes are still good.

        Raises:
            FrameError: kind ``"range"`` if a value is outside its signal's range or value table.
            TypeError: if ``frame`` is not one of the mapped frame classes.
        """
        if not beyond_range:
            encoder = self._encoders.get(type(frame))
            if encoder is not None:
                msg = encoder(frame, self._tx)
                if msg is not None:
                    return msg
        # Anything the straight-line code does not take (and it has changed nothing then).
        return self._encode_general(frame, beyond_range)

    def _encode_general(self, frame: Frame, beyond_range: bool) -> can.Message:
        """:meth:`encode` for every message and every case: the reference the straight-line
        code agrees with, and what raises each error."""
        spec = self._by_type.get(type(frame))
        if spec is None:
            raise TypeError(f"not a frame of {self.path.name} (or not mapped): {frame!r}")
        raws = [0] * spec.n_signals
        for f in spec.fields:
            kind = f.kind
            if kind is _COMMAND:
                key = (bool(frame.fill), bool(frame.vent))
                raw = f.to_raw.get(key)
                if raw is None:
                    raise self._encode_range_error(spec, f, key)
                raws[f.index] = raw
                continue
            value = getattr(frame, f.name)
            if kind is _BOOL:
                raw = 1 if value else 0
            elif kind is _FLOAT:
                inside = value is not None and f.low <= value <= f.high  # NaN is not
                if not inside and not (beyond_range and value is not None
                                       and math.isfinite(value)):
                    raise self._encode_range_error(spec, f, value)
                # cantools' rule (LinearConversion.numeric_scaled_to_raw)
                raw = (float(value) - f.offset) / f.scale
                raw = raw if f.raw_low == -math.inf else round(raw)
                if beyond_range:
                    raw = min(max(raw, f.width_low), f.width_high)
                    raw = raw if f.raw_low == -math.inf else int(raw)
            elif kind is _ENUM:
                raw = f.to_raw.get(value)
                if raw is None:
                    raise self._encode_range_error(spec, f, value)
            else:
                if type(value) is not int:
                    try:
                        value = operator.index(value)
                    except TypeError:
                        raise self._encode_range_error(spec, f, value) from None
                if not f.low <= value <= f.high:
                    raise self._encode_range_error(spec, f, value)
                raw = int(value)
            raws[f.index] = raw
        counter = 0
        if spec.own_counter_index is not None:
            tx = self._tx
            if tx is None:
                raise ProtocolError(
                    f"{spec.label}: its E2E counter {spec.own_counter_signal} is the sender's "
                    "own (no role carries it); encode through the sender's codec.endpoint()")
            counter = tx[spec.slot]
            tx[spec.slot] = (counter + 1) % spec.own_counter_modulus
            raws[spec.own_counter_index] = counter
        elif spec.counter_index is not None:
            counter = raws[spec.counter_index]
        data = spec.packer.pack(raws)
        if spec.length > len(data):
            data.extend(bytes(spec.length - len(data)))
        spec.scheme.seal(spec.frame_id, data, counter)
        if spec.is_fd:
            return can.Message(arbitration_id=spec.frame_id, is_extended_id=spec.extended,
                               data=data, is_fd=True, bitrate_switch=spec.brs)
        return can.Message(arbitration_id=spec.frame_id, is_extended_id=spec.extended,
                           dlc=spec.length, data=data)

    def decode(self, msg: can.Message) -> Frame:
        """The typed frame of a ``can.Message``.

        Raises:
            FrameError: kind ``"unknown_id"`` (ID not mapped, standard/extended not as the DBC
                says, error frame, another multiplexer page), ``"length"`` (DLC not the DBC's,
                remote frame, CAN FD where the DBC says classic or back), ``"crc"`` (the
                integrity check fails) or ``"range"`` (a value outside its range or value
                table). The message names the frame and what was expected.
        """
        decoder = self._decoders.get((msg.arbitration_id, msg.is_extended_id))
        if decoder is not None and not msg.is_error_frame:
            frame = decoder(msg, self._rx)
            if frame is not None:
                return frame
        # Anything the straight-line code does not take (and it has changed nothing then).
        return self._decode_general(msg)

    def _decode_general(self, msg: can.Message) -> Frame:
        """:meth:`decode` for every message and every case: the reference the straight-line
        code agrees with, and what raises each error."""
        spec = self._by_key.get((msg.arbitration_id, msg.is_extended_id))
        if spec is None or msg.is_error_frame:
            raise self._unknown_error(msg)
        data = msg.data
        if len(data) != spec.length or msg.is_remote_frame or bool(msg.is_fd) != spec.is_fd:
            raise self._length_error(spec, msg)
        raws = spec.packer.unpack(data)
        if raws is None:
            raise FrameError(
                "unknown_id", f"{spec.label}: another multiplexer page than the mapping reads",
                frame_id=spec.frame_id, frame_name=spec.name)
        counter = raws[spec.counter_index] if spec.counter_index is not None else 0
        problem = spec.scheme.check(spec.frame_id, data, counter)
        if problem is not None:
            raise FrameError(
                "crc", f"{spec.label}: {problem}; data {bytes(data).hex(' ')}",
                frame_id=spec.frame_id, frame_name=spec.name)
        if spec.own_counter_index is not None and self._rx is not None:
            problem = _out_of_sequence(self._rx, spec, counter)
            if problem is not None:
                raise _counter_error(spec, problem)
        kwargs = dict(spec.defaults) if spec.defaults else {}
        for f in spec.fields:
            raw = raws[f.index]
            kind = f.kind
            if kind is _BOOL:
                value = raw == 1 if f.raw_high == 1 else raw != 0
            elif kind is _ENUM:
                value = f.from_raw.get(raw)
                if value is None:
                    raise self._decode_range_error(spec, f, raw)
            elif kind is _COMMAND:
                pair = f.from_raw.get(raw)
                if pair is None:
                    raise self._decode_range_error(spec, f, raw)
                kwargs["fill"], kwargs["vent"] = pair
                continue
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
            f"{what} (DLC {msg.dlc}) is not a frame of {self.path.name}; it has {self._known}",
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
        want = "a CAN FD" if spec.is_fd else "a classic"
        return FrameError(
            "length",
            f"{spec.label}: {got}, expected {want} data frame of {spec.length} bytes",
            frame_id=spec.frame_id,
            frame_name=spec.name,
        )

    @staticmethod
    def _encode_range_error(spec: _Spec, f: _Field, value: object) -> FrameError:
        what = f"fill, vent = {value!r}" if f.kind is _COMMAND else f"{f.name} = {value!r}"
        return FrameError(
            "range",
            f"{spec.label}: cannot encode {what}; signal {f.signal} takes "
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


def _out_of_sequence(rx: list, spec: _Spec, counter: int) -> str | None:
    """The E2E receiver's counter check (E2E_P01Check/E2E_P02Check) of a bus end's receive
    counters ``rx``: None if ``counter`` follows the last one received by 1 to ``max_delta``
    (the first is taken as it is), else why not. The counter is remembered either way."""
    last = rx[spec.slot]
    rx[spec.slot] = counter
    if last is None:
        return None
    delta = (counter - last) % spec.own_counter_modulus
    if 1 <= delta <= spec.max_delta:
        return None
    what = "repeated" if delta == 0 else "wrong sequence"
    return (f"E2E counter {spec.own_counter_signal} {counter} after {last}: {what} "
            f"(in sequence: {last} + 1" + (f" to + {spec.max_delta}" if spec.max_delta > 1
                                           else "") + ")")


def _counter_error(spec: _Spec, problem: str) -> FrameError:
    return FrameError("counter", f"{spec.label}: {problem}", frame_id=spec.frame_id,
                      frame_name=spec.name)


def _read_dbc(path: Path) -> cantools.database.can.Database:
    try:
        text = read_text(path, "a DBC file")
    except ConfigError as error:
        raise ProtocolError(str(error)) from None
    try:
        return cantools.database.load_string(text, database_format="dbc", strict=True)
    except Exception as error:  # cantools raises several parse error types
        raise ProtocolError(f"{path}: cannot load the DBC: {error}") from error


@functools.lru_cache(maxsize=16)
def _load(path: Path, mapping: Path, force_cantools: bool) -> Codec:
    db = _read_dbc(path)
    protocol = mapping_mod.load_mapping(mapping, db, dbc_path=path)
    return Codec(db, path, protocol, force_cantools=force_cantools)


def load_codec(
    path: str | Path | None = None,
    mapping: str | Path | None = None,
    *,
    force_cantools: bool = False,
) -> Codec:
    """The codec of a DBC (default :func:`hil.paths.dbc_path`) through a mapping (default
    :func:`hil.paths.mapping_path`, the roles of ``fixtures/vbs.dbc``), loaded and compiled once
    per pair. ``force_cantools`` packs every message through cantools (for the cross-checks).

    Raises:
        ProtocolError: if the DBC is missing or does not parse with cantools (strict).
        ConfigError: if the mapping is missing, malformed or names what the DBC lacks.
    """
    resolved = Path(path).resolve() if path is not None else dbc_path().resolve()
    resolved_map = Path(mapping).resolve() if mapping is not None else mapping_path().resolve()
    return _load(resolved, resolved_map, force_cantools)
