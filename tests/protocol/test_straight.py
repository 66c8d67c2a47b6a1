"""The straight-line codec (:mod:`hil.protocol.straight`) against the reference, frame for frame.

The reference is the same codec forced through cantools (``force_cantools=True``): cantools'
``Message.encode``/``decode`` pack the signals and :mod:`hil.protocol.integrity`'s table CRCs seal
them, the code every frame took before the straight-line code existed. Over every fixture DBC
and mapping, and variants of them that put every integrity scheme on messages the straight-line
code serves (CRC-8 and CRC-16 reflected or not, non-contiguous bytes, every ID layout, E2E
profile 1 in each Data ID mode and profile 2 with its own counter), the two must give the same
bytes, the same frames, the same errors with the same messages and the same E2E counter state,
for values inside and outside every range and for random payloads. The examples are derandomized
(the suite's hypothesis profile), so a failure here is the same failure on every machine.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import inspect
import math
import os
import pickle
import tempfile
from pathlib import Path

import can
import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.paths import fixtures_dir
from hil.protocol import (
    ControllerState,
    ControllerStatus,
    FrameError,
    LoadCell,
    Setpoint,
    ValveCmd,
    ValveMode,
    load_codec,
)
from tests.protocol.mappings import FD_MUX

FRAME_TYPES = (LoadCell, ValveCmd, Setpoint, ControllerStatus)


def _variant(name: str, dbc_text: str, mapping_text: str) -> tuple[Path, Path]:
    """A DBC and mapping derived from the fixtures, in a temporary folder named by their
    content (each test worker imports this module; the same content, the same files)."""
    digest = hashlib.sha256((dbc_text + "\0" + mapping_text).encode()).hexdigest()[:16]
    folder = Path(tempfile.gettempdir()) / f"hil-test-straight-{name}-{digest}"
    folder.mkdir(exist_ok=True)
    paths = folder / f"{name}.dbc", folder / f"{name}.toml"
    for path, text in zip(paths, (dbc_text, mapping_text), strict=True):
        if not path.exists() or path.read_text() != text:
            partial = path.with_suffix(f".{os.getpid()}.part")
            partial.write_text(text)
            os.replace(partial, path)
    return paths


def _replace(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new)


def _e2e_dbc() -> str:
    """fixtures/vbs.dbc with 4-bit counters (E2E's) and a spare 4-bit ValveCmd counter."""
    text = (fixtures_dir() / "vbs.dbc").read_text()
    for start in (24, 48):
        text = _replace(text, f"SG_ Counter : {start}|8@1+ (1,0) [0|255]",
                        f"SG_ Counter : {start}|4@1+ (1,0) [0|15]")
    return _replace(text, ' SG_ Vent : 1|1@1+ (1,0) [0|1] "" Bench\n',
                    ' SG_ Vent : 1|1@1+ (1,0) [0|1] "" Bench\n'
                    ' SG_ Alive : 4|4@1+ (1,0) [0|15] "" Bench\n')


def _with_integrity(mapping: str, per_role: dict[str, str]) -> str:
    for table, integrity in per_role.items():
        mapping = _replace(mapping, f"[{table}]\n", f"[{table}]\nintegrity = {integrity}\n")
    return mapping


def _protocols() -> list[tuple[str, Path, Path]]:
    vbs, vbs_map = fixtures_dir() / "vbs.dbc", (fixtures_dir() / "vbs.toml").read_text()
    alt, alt_map = fixtures_dir() / "vbs-alt.dbc", (fixtures_dir() / "vbs-alt.toml").read_text()
    e2e = _e2e_dbc()
    out = [("vbs", vbs, fixtures_dir() / "vbs.toml"),
           ("vbs-alt", alt, fixtures_dir() / "vbs-alt.toml"),
           ("fd-mux", FD_MUX["dbc"], FD_MUX["mapping"])]
    variants = {
        # A reflected CRC-8 over scattered bytes behind the ID high byte first.
        "crc8-maxim": (vbs.read_text(), _replace(
            vbs_map, 'scheme = "crc8-sae-j1850"\nsignal = "CRC"',
            'scheme = "crc"\npreset = "crc-8/maxim-dow"\nsignal = "CRC"\nbytes = "0,2-6"\n'
            'id = "be16"')),
        # CRC-16s off the 0x1021 C path (reflected, other polynomial) and on it (init 0).
        "crc16-arc": (alt.read_text(), _replace(alt_map, 'preset = "crc-16/ccitt-false"',
                                                'preset = "crc-16/arc"')),
        "crc16-kermit": (alt.read_text(), _replace(
            _replace(alt_map, 'preset = "crc-16/ccitt-false"', 'preset = "crc-16/kermit"'),
            'id = "be32"', 'id = "le32"')),
        "crc16-xmodem": (alt.read_text(), _replace(
            _replace(alt_map, 'preset = "crc-16/ccitt-false"', 'preset = "crc-16/xmodem"'),
            'bytes = "0-5"', 'bytes = "1,3-5"')),
        # E2E profile 1 in three Data ID modes, profile 2 on its own counter.
        "e2e-a": (e2e, _with_integrity(vbs_map, {
            "loadcell": '{ scheme = "e2e-p1", signal = "CRC", data_id = 0x0100, '
                        'data_id_mode = "both" }',
            "valve": '{ scheme = "e2e-p2", signal = "CRC", counter = "Alive", '
                     'data_ids = [3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53, 59], '
                     'max_delta_counter = 2 }',
            "setpoint": '{ scheme = "e2e-p1", signal = "CRC", data_id = 0x0280, '
                        'data_id_mode = "alt" }',
            "status": '{ scheme = "e2e-p1", signal = "CRC", data_id = 0x0A07, '
                      'data_id_mode = "nibble" }'})),
        "e2e-b": (e2e, _with_integrity(vbs_map, {
            "loadcell": '{ scheme = "e2e-p1", signal = "CRC", data_id = 0x3412, '
                        'data_id_mode = "low" }',
            "status": '{ scheme = "e2e-p2", signal = "CRC", data_ids = '
                      '[9, 8, 7, 6, 5, 4, 3, 2, 1, 0, 255, 254, 253, 252, 251, 250] }'})),
    }
    for name, (dbc_text, mapping_text) in variants.items():
        out.append((name, *_variant(name, dbc_text, mapping_text)))
    return out


PROTOCOLS = _protocols()
IDS = [name for name, _, _ in PROTOCOLS]
#: What each protocol's codec serves with straight-line code (the rest: the general path).
STRAIGHT = {
    "vbs": set(FRAME_TYPES), "vbs-alt": set(FRAME_TYPES), "fd-mux": {ValveCmd, Setpoint},
    "crc8-maxim": set(FRAME_TYPES), "crc16-arc": set(FRAME_TYPES),
    "crc16-kermit": set(FRAME_TYPES), "crc16-xmodem": set(FRAME_TYPES),
    "e2e-a": set(FRAME_TYPES), "e2e-b": set(FRAME_TYPES),
}


def _pair(dbc: Path, mapping: Path):
    """(straight-line codec, reference codec), each a bus end of its own."""
    return (load_codec(dbc, mapping).endpoint(),
            load_codec(dbc, mapping, force_cantools=True).endpoint())


def _outcome(fn, *args):
    """What a codec call gave: the message's every field or the frame, or the error in full."""
    try:
        got = fn(*args)
    except (FrameError, TypeError, ValueError, OverflowError) as error:
        return ("error", type(error).__name__, getattr(error, "kind", None), str(error),
                getattr(error, "frame_id", None), getattr(error, "frame_name", None))
    if isinstance(got, can.Message):
        return ("message", got.arbitration_id, got.is_extended_id, got.is_fd,
                got.bitrate_switch, got.dlc, type(got.data).__name__, bytes(got.data),
                got.is_remote_frame, got.is_error_frame, got.timestamp, got.channel)
    return ("frame", type(got).__name__, repr(got))


@pytest.mark.parametrize(("name", "dbc", "mapping"), PROTOCOLS, ids=IDS)
def test_the_straight_line_code_serves_the_messages_it_can(name, dbc, mapping):
    codec = load_codec(dbc, mapping)
    served = {t for t in FRAME_TYPES if codec.has(t) and codec.uses_fast_path(t)}
    assert served == STRAIGHT[name]
    reference = load_codec(dbc, mapping, force_cantools=True)
    assert not any(reference.uses_fast_path(t) for t in FRAME_TYPES if reference.has(t))


def _value(f, draw):
    """A value for one field: mostly in range, sometimes just outside, sometimes absurd."""
    if f.kind == "bool":
        return draw(st.sampled_from([False, True, 0, 1, 2, None]))
    if f.to_raw is not None and f.kind != "command":
        members = sorted(f.to_raw)
        return draw(st.one_of(st.sampled_from(members), st.sampled_from(members),
                              st.sampled_from([None, 99, -1, 1.5, "RUN"])))
    step = abs(f.scale) if f.kind == "float" else 1
    low, high = f.low, f.high
    inside = st.integers(0, 4000).map(lambda k: low + (high - low) * k / 4000)
    edge = st.sampled_from([low, high, low - step, high + step, low - step / 3,
                            high + step / 3, high + 1e-9])
    absurd = st.sampled_from([math.nan, math.inf, -math.inf, None, "1", 1e30, True])
    if f.kind == "float":
        return draw(st.one_of(inside, inside, edge, absurd))
    whole = st.integers(math.ceil(low), math.floor(high))
    return draw(st.one_of(whole, whole, edge.map(lambda v: int(v) if math.isfinite(v) else v),
                          edge, absurd, st.sampled_from([2**70, -(2**70)])))


@st.composite
def _frames(draw, codec):
    frame_type = draw(st.sampled_from([t for t in FRAME_TYPES if codec.has(t)]))
    spec = codec._spec_of(frame_type)
    values = {}
    for f in spec.fields:
        if f.kind == "command":
            pairs = [*sorted(f.to_raw), (True, True), (1, 0), (None, 0)]
            values["fill"], values["vent"] = draw(st.sampled_from(pairs))
        else:
            values[f.name] = _value(f, draw)
    required = {LoadCell: {"counter": None}, ValveCmd: {"fill": False, "vent": False},
                Setpoint: {"deadband_lbf": None}, ControllerStatus: {"state": ControllerState.RUN}}
    for key, default in required[frame_type].items():
        values.setdefault(key, default)
    return frame_type(**values)


@pytest.mark.parametrize(("name", "dbc", "mapping"), PROTOCOLS, ids=IDS)
@settings(max_examples=120, derandomize=True)
@given(data=st.data())
def test_encode_gives_the_reference_bytes_and_errors(name, dbc, mapping, data):
    ours, reference = _pair(dbc, mapping)
    shared, shared_reference = load_codec(dbc, mapping), load_codec(dbc, mapping,
                                                                    force_cantools=True)
    for _ in range(data.draw(st.integers(1, 4), label="frames")):
        frame = data.draw(_frames(ours), label="frame")
        got = _outcome(ours.encode, frame)
        assert got == _outcome(reference.encode, frame)
        assert ours._tx == reference._tx  # an own E2E counter counts the same frames
        # The shared codec (no counters of its own) and fault injection's beyond_range too.
        assert _outcome(shared.encode, frame) == _outcome(shared_reference.encode, frame)
        assert (_outcome(lambda f: ours.encode(f, beyond_range=True), frame)
                == _outcome(lambda f: reference.encode(f, beyond_range=True), frame))
        assert ours._tx == reference._tx
        if got[0] == "message" and ours.uses_fast_path(type(frame)):
            # The straight-line decoder itself reads a good frame (a fallback to the general
            # path would give the same answer, slower: this is what says it does not).
            msg = can.Message(arbitration_id=got[1], is_extended_id=got[2], is_fd=got[3],
                              bitrate_switch=got[4], dlc=got[5], data=bytearray(got[7]))
            expected = _outcome(shared_reference.decode, msg)
            straight = shared._decoders[(got[1], got[2])](msg, None)
            if expected[0] == "frame":  # (not, e.g., E2E profile 1's invalid counter 15)
                assert straight is not None
                assert ("frame", type(straight).__name__, repr(straight)) == expected
            else:
                assert straight is None
        if got[0] == "message":
            # What cantools reads from the bytes is the frame's raw values.
            message = ours.message(type(frame))
            decoded = message.decode(got[7][:message.length], decode_choices=False,
                                     scaling=False)
            spec = ours._spec_of(type(frame))
            for f in spec.fields:
                if f.kind in ("int",):
                    assert decoded[f.signal] == getattr(frame, f.name)


def _payloads(codec, reference):
    """Random payloads on the mapped IDs, half of them with integrity bytes that pass."""
    keys = [(t, codec.frame_key(t)) for t in FRAME_TYPES if codec.has(t)]

    @st.composite
    def build(draw):
        frame_type, (frame_id, extended) = draw(st.sampled_from(keys))
        spec = reference._spec_of(frame_type)
        length = draw(st.one_of(st.just(spec.length), st.just(spec.length),
                                st.integers(0, 9), st.just(16)))
        data = bytearray(draw(st.binary(min_size=length, max_size=length)))
        if draw(st.booleans()) and length == spec.length:
            raws = spec.packer.unpack(data)
            if raws is not None:
                counter = raws[spec.counter_index] if spec.counter_index is not None else 0
                spec.scheme.seal(spec.frame_id, data, counter)
        fd = spec.is_fd if draw(st.integers(0, 9)) else not spec.is_fd
        remote = draw(st.integers(0, 19)) == 0
        error = draw(st.integers(0, 29)) == 0
        return can.Message(arbitration_id=frame_id, is_extended_id=extended, is_fd=fd,
                           is_remote_frame=remote, is_error_frame=error,
                           data=None if remote else data, check=False)
    return build()


@pytest.mark.parametrize(("name", "dbc", "mapping"), PROTOCOLS, ids=IDS)
@settings(max_examples=120, derandomize=True)
@given(data=st.data())
def test_decode_gives_the_reference_frames_and_errors(name, dbc, mapping, data):
    ours, reference = _pair(dbc, mapping)
    shared, shared_reference = load_codec(dbc, mapping), load_codec(dbc, mapping,
                                                                    force_cantools=True)
    for _ in range(data.draw(st.integers(1, 6), label="frames")):
        msg = data.draw(_payloads(ours, reference), label="msg")
        before = bytes(msg.data)
        assert _outcome(ours.decode, msg) == _outcome(reference.decode, msg)
        assert ours._rx == reference._rx  # E2E counter checks remember the same counters
        assert _outcome(shared.decode, msg) == _outcome(shared_reference.decode, msg)
        assert bytes(msg.data) == before  # decoding reads, never writes


@pytest.mark.parametrize(("name", "dbc", "mapping"), PROTOCOLS, ids=IDS)
@settings(max_examples=30, derandomize=True)
@given(data=st.data())
def test_e2e_sequences_agree_through_encode_and_decode(name, dbc, mapping, data):
    """A sender's frames, some dropped, some repeated, read by a receiver: the same frames and
    counter errors through the straight-line code as through the reference."""
    sender, sender_reference = _pair(dbc, mapping)
    receiver, receiver_reference = _pair(dbc, mapping)
    sent = []
    for _ in range(data.draw(st.integers(1, 25), label="frames")):
        frame = data.draw(_frames(sender), label="frame")
        got = _outcome(sender.encode, frame)
        assert got == _outcome(sender_reference.encode, frame)
        if got[0] == "message":
            sent.append(can.Message(arbitration_id=got[1], is_extended_id=got[2],
                                    is_fd=got[3], bitrate_switch=got[4], dlc=got[5],
                                    data=bytearray(got[7])))
    for msg in sent:
        for _ in range(data.draw(st.sampled_from([0, 1, 1, 1, 2]), label="copies")):
            assert _outcome(receiver.decode, msg) == _outcome(receiver_reference.decode, msg)
            assert receiver._rx == receiver_reference._rx
        if data.draw(st.integers(0, 7), label="resync") == 0:
            receiver.resync()
            receiver_reference.resync()


@pytest.mark.parametrize(("dbc", "mapping"), [
    (fixtures_dir() / "vbs.dbc", fixtures_dir() / "vbs.toml"),
    (fixtures_dir() / "vbs-alt.dbc", fixtures_dir() / "vbs-alt.toml"),
], ids=["vbs", "vbs-alt"])
def test_the_straight_line_code_calls_no_cantools(dbc, mapping, monkeypatch):
    """Intel and Motorola alike: once compiled, a frame is packed and read without cantools
    (before this code, every vbs-alt frame went through ``Message.encode``/``decode``)."""
    codec = load_codec(dbc, mapping)

    def refuse(*args, **kwargs):
        raise AssertionError("cantools called on the hot path")

    monkeypatch.setattr(cantools.database.can.Message, "encode", refuse)
    monkeypatch.setattr(cantools.database.can.Message, "decode", refuse)
    frames = [LoadCell(force_lbf=-12.34, counter=7, motors_running=True),
              ValveCmd(fill=True, vent=False, mode=ValveMode.REGULATE, echo_counter=7,
                       estimate_lbf=3.25),
              Setpoint(setpoint_lbf=15.0, deadband_lbf=1.25),
              ControllerStatus(state=ControllerState.RUN, rejected_crc=3, counter=5)]
    for frame in frames:
        # The straight-line functions themselves take these frames (no fallback).
        msg = codec._encoders[type(frame)](frame, None)
        assert msg is not None
        assert codec._decoders[codec.frame_key(type(frame))](msg, None) is not None
        back = codec.decode(codec.encode(frame))
        assert type(back) is type(frame)
        for field in dataclasses.fields(frame):
            mine, theirs = getattr(frame, field.name), getattr(back, field.name)
            if isinstance(mine, float) and codec.has(type(frame), field.name):
                assert math.isclose(mine, theirs, abs_tol=codec.field_resolution(
                    type(frame), field.name))


def test_every_message_of_the_fixtures_is_served_without_cantools_strings():
    """What runs is plain Python over the DBC's numbers: no cantools object is named by the
    generated code (its globals are tables, value maps, the frame class and can.Message)."""
    for dbc, mapping in ((fixtures_dir() / "vbs.dbc", fixtures_dir() / "vbs.toml"),
                         (fixtures_dir() / "vbs-alt.dbc", fixtures_dir() / "vbs-alt.toml")):
        codec = load_codec(dbc, mapping)
        functions = [*codec._encoders.values(), *codec._decoders.values()]
        assert len(functions) == 8
        for fn in functions:
            assert "for " not in fn.source and "while " not in fn.source
            for value in fn.__globals__.values():
                module = getattr(type(value), "__module__", "") or ""
                assert not module.startswith("cantools"), fn.source


# --- the frames' constructor ------------------------------------------------------------------


def _twin(cls):
    """The same dataclass as dataclass writes it, without the quicker __init__."""
    return dataclasses.dataclass(frozen=True, slots=True)(type(
        cls.__name__, (), {"__annotations__": dict(cls.__annotations__),
                           "__module__": cls.__module__, "__qualname__": cls.__qualname__,
                           **{f.name: f.default for f in dataclasses.fields(cls)
                              if f.default is not dataclasses.MISSING}}))


@pytest.mark.parametrize("cls", FRAME_TYPES, ids=lambda c: c.__name__)
def test_the_quick_constructor_keeps_the_dataclass_api(cls):
    twin = _twin(cls)
    assert str(inspect.signature(cls)) == str(inspect.signature(twin))
    required = [f.name for f in dataclasses.fields(cls) if f.default is dataclasses.MISSING]
    args = {name: 1 for name in required}
    frame, other = cls(**args), twin(**args)
    assert repr(frame) == repr(other)
    assert dataclasses.astuple(frame) == dataclasses.astuple(other)
    assert frame == cls(**args) and hash(frame) == hash(cls(**args))
    assert frame != cls(**{**args, required[0]: 2})
    positional = cls(*[getattr(frame, f.name) for f in dataclasses.fields(cls)])
    assert positional == frame
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(frame, required[0], 2)
    for instance in (frame, other):  # slots: no stray attributes (3.11 says so oddly)
        with pytest.raises((AttributeError, TypeError)):
            instance.not_a_field = 1
    assert repr(pickle.loads(pickle.dumps(frame))) == repr(frame)  # (NaN != NaN)
    assert repr(copy.deepcopy(frame)) == repr(frame)
    assert dataclasses.replace(frame, **{required[0]: 3}) == cls(**{**args, required[0]: 3})
    with pytest.raises(TypeError) as ours:
        cls()
    with pytest.raises(TypeError) as theirs:
        twin()
    assert str(ours.value) == str(theirs.value)
    with pytest.raises(TypeError, match="unexpected keyword argument 'bogus'"):
        cls(**args, bogus=1)
