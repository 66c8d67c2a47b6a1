"""Straight-line encode and decode of one message, generated once per (DBC, mapping).

:class:`hil.protocol.codec.Codec` compiles each message its mapping maps into two plain Python
functions written for that message alone: every signal's shift, mask, range and scale a
constant in the code, the integrity scheme's CRC unrolled byte by byte over a precomputed table
(CRC-16 with polynomial 0x1021 through the standard library's C ``binascii.crc_hqx``), the frame
built positionally. Nothing is skipped: every frame is still packed into bytes and read back
from them, every CRC and E2E check still runs, every value is still range-checked.

The generated code only ever takes the common case. Whenever it meets anything else (a value
out of range, a type it does not expect, a CRC that fails, a length the DBC does not give, an
E2E counter the shared codec cannot send) it returns None *before any side effect*, and the
codec's general path (:meth:`Codec._encode_general` / :meth:`Codec._decode_general`, the
reference implementation) does the frame again and raises exactly the error it always raised.
One exception: an E2E counter out of sequence raises here, after the frame passed every other
check. The general path checks the sequence before the ranges and value tables; the two agree
only because a frame that fails a range here returns None first, and the general path then
does the whole frame, its sequence check included (tests/protocol/test_straight.py holds them
to the same errors and counter state).

Which messages get straight-line code (:func:`eligible`): not multiplexed, every mapped signal
an integer (Intel or Motorola, signed or not, any scale), the frame exactly the DBC's length.
Everything else (multiplexed pages, float signals, CAN FD padding) keeps the general path.
``tests/protocol/test_straight.py`` checks the output byte for byte against cantools.
"""

from __future__ import annotations

import binascii
import inspect
import linecache
from collections.abc import Callable
from typing import Any

import can

from hil.protocol import integrity

_BOOL, _INT, _FLOAT, _ENUM, _COMMAND = "bool", "int", "float", "enum", "command"

#: ``can.Message``'s parameters in python-can 4's order: called positionally when its
#: signature still starts so (a keyword call costs 40 % more of the constructor), else by name.
_MESSAGE_ARGS = ("timestamp", "arbitration_id", "is_extended_id", "is_remote_frame",
                 "is_error_frame", "channel", "dlc", "data", "is_fd", "is_rx", "bitrate_switch")
_POSITIONAL = tuple(inspect.signature(can.Message).parameters)[:len(_MESSAGE_ARGS)] == \
    _MESSAGE_ARGS


def _message(frame_id: int, extended: bool, dlc: int | None, fd: bool, brs: bool) -> str:
    """A ``can.Message`` call as python-can's own constructor gets it from the general path."""
    if _POSITIONAL:
        head = f"_Message(0.0, {frame_id}, {extended}, False, False, None, {dlc}, data"
        return head + (f", True, True, {brs})" if fd else ")")
    if fd:
        return (f"_Message(arbitration_id={frame_id}, is_extended_id={extended}, data=data, "
                f"is_fd=True, bitrate_switch={brs})")
    return (f"_Message(arbitration_id={frame_id}, is_extended_id={extended}, dlc={dlc}, "
            f"data=data)")


def eligible(spec: Any) -> bool:
    """Whether :func:`compile_spec` can write ``spec``'s message as straight-line code."""
    message = spec.message
    if message.is_multiplexed() or spec.length != message.length:
        return False
    by_name = {s.name: s for s in message.signals}
    return all(not by_name[name].is_float for name in spec.signal_names)


class _Source:
    """Python source being written, with the objects it names."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self.names: dict[str, Any] = {}

    def line(self, text: str, indent: int = 1) -> None:
        self.lines.append("    " * indent + text)

    def name(self, prefix: str, value: Any) -> str:
        """A global of the generated code bound to ``value``."""
        key = f"_{prefix}{len(self.names)}"
        self.names[key] = value
        return key


def _slot(signal, length_bytes: int) -> tuple[str, int]:
    """(byte order of the integer it lives in, shift of its least significant bit there)."""
    if signal.byte_order == "little_endian":
        return "little", signal.start
    # Motorola: ``start`` is the MSB in the DBC's sawtooth numbering; count from the left.
    msb = (signal.start // 8) * 8 + (7 - signal.start % 8)
    lsb = msb + signal.length - 1
    shift = length_bytes * 8 - 1 - lsb
    if shift < 0:  # pragma: no cover - cantools refuses such a DBC on load
        raise ValueError(f"signal {signal.name} runs past the end of its message")
    return "big", shift


def _crc8_lines(src: _Source, table: str, register: str, indices, data: str) -> None:
    for i in indices:
        src.line(f"r = {table}[r ^ {data}[{i}]]" if register == "r"
                 else f"r = {table}[{register} ^ {data}[{i}]]")
        register = "r"
    if register != "r":
        src.line(f"r = {register}")


def _crc16_lines(src: _Source, model: integrity.CrcModel, register: str, indices,
                 data: str) -> None:
    """``r`` = the register after ``indices`` of ``data``, from ``register``."""
    indices = tuple(indices)
    if model.poly == 0x1021 and not model.reflect_in:
        span = indices and indices == tuple(range(indices[0], indices[-1] + 1))
        body = (f"{data}[{indices[0]}:{indices[-1] + 1}]" if span
                else "bytes((" + "".join(f"{data}[{i}], " for i in indices) + "))")
        src.line(f"r = _hqx({body}, {register})")
        return
    table = src.name("T", model._table)
    src.line(f"r = {register}")
    for i in indices:
        if model.reflect_in:
            src.line(f"r = (r >> 8) ^ {table}[(r ^ {data}[{i}]) & 0xFF]")
        else:
            src.line(f"r = ((r << 8) & 0xFFFF) ^ {table}[((r >> 8) ^ {data}[{i}]) & 0xFF]")


def _finish(src: _Source, model: integrity.CrcModel) -> str:
    """An expression for the CRC value of the register ``r``."""
    if model.reflect_in != model.reflect_out:
        return f"{src.name('F', model.finish)}(r)"
    return f"(r ^ {model.xor_out})" if model.xor_out else "r"


def _crc_lines(src: _Source, spec: Any, data: str, counter: str) -> tuple[str, tuple[int, ...]]:
    """Source that leaves the frame's CRC in ``crc``; returns the CRC's byte indices (MSB
    first), or ``None`` for a scheme this module does not write out (call its seal/check)."""
    scheme = spec.scheme
    kind = type(scheme)
    if kind is integrity.Scheme:
        return "", ()
    if kind is integrity.CrcScheme:
        model = scheme.model
        register = str(scheme._register(spec.frame_id))
        if model.width == 8:
            _crc8_lines(src, src.name("T", model._table), register, scheme.covered, data)
        else:
            _crc16_lines(src, model, register, scheme.covered, data)
        src.line(f"crc = {_finish(src, model)}")
        return "crc", scheme.field.byte_indices
    if kind is integrity.E2EProfile1:
        model = integrity._P01_CRC
        table = src.name("T", model._table)
        low, high = scheme.data_id & 0xFF, scheme.data_id >> 8
        ids = {"both": (low, high), "low": (low,), "nibble": (low, 0)}
        if scheme.mode == "alt":
            even = model.update(model.start(), bytes((low,)))
            odd = model.update(model.start(), bytes((high,)))
            # not r<k>: those are the signals' raw values
            src.line(f"start = {odd} if {counter} % 2 else {even}")
            register = "start"
        else:
            register = str(model.update(model.start(), bytes(ids[scheme.mode])))
        i = scheme.crc_index
        covered = [j for j in range(scheme.data_length) if j != i]
        _crc8_lines(src, table, register, covered, data)
        src.line(f"crc = {_finish(src, model)}")
        return "crc", (i,)
    if kind is integrity.E2EProfile2:
        model = integrity.CRC8_H2F
        table = src.name("T", model._table)
        i = scheme.crc_index
        covered = [j for j in range(scheme.data_length) if j != i]
        _crc8_lines(src, table, str(model.start()), covered, data)
        ids = src.name("D", scheme.data_ids)
        src.line(f"r = {table}[r ^ {ids}[{counter} & 0x0F]]")
        src.line(f"crc = {_finish(src, model)}")
        return "crc", (i,)
    return None, ()  # a scheme of its own: called as it is


def compile_spec(spec: Any, counter_error: Callable, out_of_sequence: Callable,
                 ) -> tuple[Callable, Callable]:
    """The straight-line ``encode(frame, tx) -> can.Message | None`` and ``decode(msg, rx) ->
    frame | None`` of one message (see the module's docstring for what None means)."""
    return _encoder(spec), _decoder(spec, counter_error, out_of_sequence)


def _signals(spec: Any):
    by_name = {s.name: s for s in spec.message.signals}
    return [by_name[name] for name in spec.signal_names]


def _encoder(spec: Any) -> Callable:
    src = _Source()
    n = spec.length
    signals = _signals(spec)
    raws = ["0"] * len(signals)
    for f in spec.fields:
        r = f"r{f.index}"
        raws[f.index] = r
        if f.kind == _COMMAND:
            table = src.name("C", f.to_raw)
            src.line(f"{r} = {table}.get((bool(frame.fill), bool(frame.vent)))")
            src.line(f"if {r} is None: return None")
            continue
        src.line(f"v = frame.{f.name}")
        if f.kind == _BOOL:
            src.line(f"{r} = 1 if v else 0")
        elif f.kind == _FLOAT:
            src.line(f"if v is None or not {f.low!r} <= v <= {f.high!r}: return None")
            # cantools' rule (LinearConversion.numeric_scaled_to_raw), as the general path
            src.line(f"{r} = round((float(v) - {f.offset!r}) / {f.scale!r})")
        elif f.kind == _ENUM:
            table = src.name("E", f.to_raw)
            src.line(f"{r} = {table}.get(v)")
            src.line(f"if {r} is None: return None")
        else:
            src.line(f"if type(v) is not int or not {f.low!r} <= v <= {f.high!r}: return None")
            src.line(f"{r} = v")
    counter = "0"
    if spec.own_counter_index is not None:
        r = f"r{spec.own_counter_index}"
        raws[spec.own_counter_index] = r
        src.line("if tx is None: return None")  # the general path says why
        src.line(f"{r} = tx[{spec.slot}]")
        src.line(f"tx[{spec.slot}] = ({r} + 1) % {spec.own_counter_modulus}")
        counter = r
    elif spec.counter_index is not None:
        counter = raws[spec.counter_index]
    words: dict[str, list[str]] = {"little": [], "big": []}
    for signal, raw in zip(signals, raws, strict=True):
        if raw == "0":
            continue
        order, shift = _slot(signal, n)
        mask = (1 << signal.length) - 1
        words[order].append(f"(({raw} & {mask}) << {shift})" if shift else f"({raw} & {mask})")
    little = " | ".join(words["little"]) or "0"
    if words["big"]:
        big = " | ".join(words["big"])
        if words["little"]:
            src.line(f"b = ({little} | int.from_bytes(({big}).to_bytes({n}, 'big'), 'little'))"
                     f".to_bytes({n}, 'little')")
        else:
            src.line(f"b = ({big}).to_bytes({n}, 'big')")
    else:
        src.line(f"b = ({little}).to_bytes({n}, 'little')")
    crc, where = _crc_lines(src, spec, "b", counter)
    src.line("data = bytearray(b)")
    if crc is None:
        scheme = src.name("S", spec.scheme.seal)
        src.line(f"{scheme}({spec.frame_id}, data, {counter})")
    for k, index in enumerate(reversed(where)):
        shift = 8 * k
        src.line(f"data[{index}] = " + (f"({crc} >> {shift}) & 0xFF" if shift else
                                        f"{crc} & 0xFF" if len(where) > 1 else crc))
    src.line("return " + _message(spec.frame_id, spec.extended, None if spec.is_fd else n,
                                  spec.is_fd, spec.brs))
    return _build(src, "encode", "frame, tx", spec)


def _decoder(spec: Any, counter_error: Callable, out_of_sequence: Callable) -> Callable:
    src = _Source()
    n = spec.length
    signals = _signals(spec)
    src.line("data = msg.data")
    src.line(f"if len(data) != {n} or msg.is_remote_frame or bool(msg.is_fd) is not "
             f"{spec.is_fd}: return None")
    orders = {_slot(s, n)[0] for s in signals}
    if "little" in orders:
        src.line("w = int.from_bytes(data, 'little')")
    if "big" in orders:
        src.line("m = int.from_bytes(data, 'big')")
    for k, signal in enumerate(signals):
        order, shift = _slot(signal, n)
        word = "w" if order == "little" else "m"
        mask = (1 << signal.length) - 1
        got = f"(({word} >> {shift}) & {mask})" if shift else f"({word} & {mask})"
        if signal.is_signed:
            half = 1 << (signal.length - 1)
            got = f"(({got} ^ {half}) - {half})"  # two's complement, without a branch
        src.line(f"r{k} = {got}")
    counter = f"r{spec.counter_index}" if spec.counter_index is not None else "0"
    if type(spec.scheme) is integrity.E2EProfile1:
        src.line(f"if {counter} == 15: return None")  # invalid in profile 1
    crc, where = _crc_lines(src, spec, "data", counter)
    if crc is None:
        check = src.name("K", spec.scheme.check)
        src.line(f"if {check}({spec.frame_id}, data, {counter}) is not None: return None")
    elif where:
        got = " | ".join(f"(data[{index}] << {8 * k})" if k else f"data[{index}]"
                         for k, index in enumerate(reversed(where)))
        src.line(f"if {crc} != {got}: return None")
    values: dict[str, str] = {}
    for f in spec.fields:
        r = f"r{f.index}"
        v = f"v{f.index}"
        if f.kind == _BOOL:
            src.line(f"{v} = {r} == 1" if f.raw_high == 1 else f"{v} = {r} != 0")
        elif f.kind == _ENUM:
            src.line(f"{v} = {src.name('E', f.from_raw)}.get({r})")
            src.line(f"if {v} is None: return None")
        elif f.kind == _COMMAND:
            src.line(f"{v} = {src.name('C', f.from_raw)}.get({r})")
            src.line(f"if {v} is None: return None")
            values["fill"], values["vent"] = f"{v}[0]", f"{v}[1]"
            continue
        else:
            src.line(f"if not {f.raw_low!r} <= {r} <= {f.raw_high!r}: return None")
            # cantools' raw_to_scaled, as the general path
            src.line(f"{v} = {r} * {f.scale!r} + {f.offset!r}" if f.kind == _FLOAT
                     else f"{v} = {r}")
        values[f.name] = v
    if spec.own_counter_index is not None:
        # After every other check (see the module's docstring): a rejected frame keeps its place.
        seq = src.name("Q", out_of_sequence)
        err = src.name("X", counter_error)
        spec_name = src.name("P", spec)
        src.line("if rx is not None:")
        src.line(f"problem = {seq}(rx, {spec_name}, {counter})", 2)
        src.line(f"if problem is not None: raise {err}({spec_name}, problem)", 2)
    args = []
    for field_name in spec.field_order:
        if field_name in values:
            args.append(values[field_name])
        else:
            args.append(src.name("V", spec.defaults[field_name]))
    src.line(f"return {src.name('K', spec.cls)}({', '.join(args)})")
    return _build(src, "decode", "msg, rx", spec)


def _build(src: _Source, kind: str, params: str, spec: Any) -> Callable:
    text = f"def {kind}({params}):\n" + "\n".join(src.lines) + "\n"
    namespace: dict[str, Any] = {"_Message": can.Message, "_hqx": binascii.crc_hqx,
                                 **src.names}
    # A file name a traceback (and bench_fast.py --profile) can place, its lines in linecache.
    filename = f"<hil/protocol/straight.py: {kind} {spec.label} {id(spec):x}>"
    linecache.cache[filename] = (len(text), None, text.splitlines(True), filename)
    code = compile(text, filename, "exec")
    exec(code, namespace)  # our own source, from the DBC's numbers only
    fn = namespace[kind]
    fn.source = text  # for a reader (and the tests) to see what runs
    return fn
