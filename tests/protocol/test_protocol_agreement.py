"""The hand-written packer and cantools agree bit for bit, over every message of every DBC here.

The fast path (:class:`hil.protocol.codec._FastPacker`) is used only for Intel, non-multiplexed
integer messages; every other message goes through cantools. Both are checked against
``cantools.Message.encode``/``decode`` on random raw values (derandomized by the suite's
hypothesis profile), and the whole codec against the same codec forced through cantools.
"""

from __future__ import annotations

import math
from pathlib import Path

import can
import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.paths import fixtures_dir
from hil.protocol import (
    KINDS,
    ControllerStatus,
    FrameError,
    LoadCell,
    Setpoint,
    ValveCmd,
    load_codec,
)
from hil.protocol.codec import _FastPacker
from hil.protocol.mapping import is_fast

DATA = Path(__file__).parent / "data"
#: Every DBC of the repository's fixtures and of these tests, with its mapping.
PROTOCOLS = [
    (fixtures_dir() / "vbs.dbc", fixtures_dir() / "vbs.toml"),
    (fixtures_dir() / "vbs-alt.dbc", fixtures_dir() / "vbs-alt.toml"),
    (DATA / "vbs-fd-mux.dbc", DATA / "vbs-fd-mux.toml"),
]
MESSAGES = [
    pytest.param(dbc, message.name, id=f"{dbc.stem}-{message.name}")
    for dbc, _ in PROTOCOLS
    for message in cantools.database.load_file(dbc, strict=True).messages
]


def _raw_strategy(signal) -> st.SearchStrategy:
    if signal.is_signed:
        return st.integers(-(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1)
    return st.integers(0, (1 << signal.length) - 1)


def test_every_dbc_has_messages_on_both_paths():
    paths = {is_fast(m) for dbc, _ in PROTOCOLS
             for m in cantools.database.load_file(dbc, strict=True).messages}
    assert paths == {True, False}


@pytest.mark.parametrize(("dbc", "name"), MESSAGES)
@settings(max_examples=150)
@given(data=st.data())
def test_fast_packer_agrees_with_cantools_bit_for_bit(dbc, name, data):
    message = cantools.database.load_file(dbc, strict=True).get_message_by_name(name)
    if not is_fast(message):
        # cantools itself packs these; the codec's own agreement is checked below.
        assert message.is_multiplexed() or any(
            s.byte_order == "big_endian" or s.is_float for s in message.signals)
        return
    names = [s.name for s in message.signals]
    raws = [data.draw(_raw_strategy(s), label=s.name) for s in message.signals]
    packer = _FastPacker(message, names)
    ours = bytes(packer.pack(raws))
    theirs = message.encode(dict(zip(names, raws, strict=True)), scaling=False, strict=False,
                            padding=False)
    assert ours == theirs
    decoded = message.decode(theirs, scaling=False, decode_choices=False)
    assert packer.unpack(theirs) == [decoded[n] for n in names]


def _frames(codec) -> st.SearchStrategy:
    """Random frames inside every mapped field's range."""
    strategies = []
    for frame_type in (LoadCell, ValveCmd, Setpoint, ControllerStatus):
        if not codec.has(frame_type):
            continue
        spec = codec._spec_of(frame_type)
        kwargs = {}
        for f in spec.fields:
            if f.kind == "command":
                pair = st.sampled_from(sorted(f.to_raw))
                kwargs["fill"] = pair  # unpacked below
            elif f.to_raw is not None:
                kwargs[f.name] = st.sampled_from(sorted(f.to_raw))
            elif f.kind == "bool":
                kwargs[f.name] = st.booleans()
            elif f.kind == "float":
                low = f.raw_low if math.isfinite(f.raw_low) else -1000
                high = f.raw_high if math.isfinite(f.raw_high) else 1000
                kwargs[f.name] = st.integers(int(low), int(high)).map(
                    lambda raw, f=f: raw * f.scale + f.offset).filter(
                    lambda v, f=f: f.low <= v <= f.high)
            else:
                kwargs[f.name] = st.integers(int(f.low), int(f.high))

        def build(values, frame_type=frame_type, spec=spec):
            values = dict(values)
            if any(f.kind == "command" for f in spec.fields):
                values["fill"], values["vent"] = values["fill"]
            if frame_type is ValveCmd:
                values.setdefault("fill", False)
                values.setdefault("vent", False)
            if frame_type is LoadCell:
                values.setdefault("counter", None)
            if frame_type is Setpoint:
                values.setdefault("deadband_lbf", None)
            if frame_type is ControllerStatus:
                values.setdefault("state", 1)
            return frame_type(**values)

        strategies.append(st.fixed_dictionaries(kwargs).map(build))
    return st.one_of(strategies)


@pytest.mark.parametrize(("dbc", "mapping"), PROTOCOLS, ids=[d.stem for d, _ in PROTOCOLS])
@settings(max_examples=300)
@given(data=st.data())
def test_codec_gives_the_same_bytes_and_frames_as_cantools(dbc, mapping, data):
    # Each its own bus end: an E2E counter no role carries starts from 0 in both.
    codec = load_codec(dbc, mapping).endpoint()
    through_cantools = load_codec(dbc, mapping, force_cantools=True).endpoint()
    frame = data.draw(_frames(codec))
    spec = codec._spec_of(type(frame))
    ours, theirs = codec.encode(frame), through_cantools.encode(frame)
    assert bytes(ours.data) == bytes(theirs.data)
    assert (ours.arbitration_id, ours.is_extended_id, ours.is_fd) == (
        theirs.arbitration_id, theirs.is_extended_id, theirs.is_fd)
    # Decoded by the shared codecs, which keep no receive state (one frame read three times).
    shared, shared_cantools = load_codec(dbc, mapping), load_codec(dbc, mapping,
                                                                    force_cantools=True)
    assert shared.decode(ours) == shared_cantools.decode(ours)
    # And cantools reads what the codec wrote as the same physical values.
    message = codec.message(type(frame))
    decoded = message.decode(bytes(ours.data), decode_choices=False)
    back = shared.decode(ours)
    for f in spec.fields:
        if f.kind in ("float",):
            lbf = decoded[f.signal] * (f.scale / message.get_signal_by_name(f.signal).scale)
            assert math.isclose(getattr(back, f.name), lbf, rel_tol=1e-9, abs_tol=1e-9)


def _random_frames(codec) -> st.SearchStrategy:
    keys = [codec.frame_key(t) for t in (LoadCell, ValveCmd, Setpoint, ControllerStatus)
            if codec.has(t)]
    return st.builds(
        lambda key, fd, data: can.Message(arbitration_id=key[0], is_extended_id=key[1],
                                          is_fd=fd, data=data, check=False),
        st.sampled_from(keys), st.booleans(),
        st.one_of(st.binary(min_size=8, max_size=8), st.binary(min_size=16, max_size=16),
                  st.binary(max_size=64)))


@pytest.mark.parametrize(("dbc", "mapping"), PROTOCOLS, ids=[d.stem for d, _ in PROTOCOLS])
@settings(max_examples=400)
@given(data=st.data())
def test_random_payloads_on_mapped_ids_decode_or_raise_a_frame_error(dbc, mapping, data):
    codec = load_codec(dbc, mapping)
    msg = data.draw(_random_frames(codec))
    try:
        codec.decode(msg)
    except FrameError as error:
        assert error.kind in KINDS
