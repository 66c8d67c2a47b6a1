"""The typed codec: round trips, agreement with cantools, and every way a frame is rejected."""

from __future__ import annotations

import math

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.errors import ConfigError, ProtocolError
from hil.protocol import (
    KINDS,
    ControllerState,
    ControllerStatus,
    FrameError,
    LoadCell,
    Setpoint,
    SetpointMode,
    ValveCmd,
    ValveMode,
    frame_crc,
    load_codec,
)
from hil.protocol.codec import signal_to_field

CODEC = load_codec()


def _lbf(bits: int, *, signed: bool = True, high: int | None = None):
    low = -(1 << (bits - 1)) if signed else 0
    top = (1 << (bits - 1)) - 1 if signed else (1 << bits) - 1
    return st.integers(low, top if high is None else high).map(lambda raw: raw / 100)


BYTE = st.integers(0, 255)

FRAMES = st.one_of(
    st.builds(
        Setpoint,
        setpoint_lbf=_lbf(16),
        deadband_lbf=_lbf(16, signed=False, high=10000),
        mode=st.sampled_from(SetpointMode),
        counter=BYTE,
    ),
    st.builds(
        LoadCell,
        force_lbf=_lbf(24),
        counter=BYTE,
        saturated=st.booleans(),
        sensor_fault=st.booleans(),
        motors_running=st.booleans(),
    ),
    st.builds(
        ValveCmd,
        fill=st.booleans(),
        vent=st.booleans(),
        mode=st.sampled_from(ValveMode),
        echo_counter=BYTE,
        estimate_lbf=_lbf(16),
    ),
    st.builds(
        ControllerStatus,
        state=st.sampled_from(ControllerState),
        watchdog_tripped=st.booleans(),
        setpoint_missing=st.booleans(),
        sensor_fault=st.booleans(),
        rejected_crc=BYTE,
        rejected_length=BYTE,
        rejected_counter=BYTE,
        rejected_unknown=BYTE,
        rejected_range=BYTE,
        counter=BYTE,
    ),
)


def _assert_same(decoded, frame):
    assert type(decoded) is type(frame)
    for name in frame.__dataclass_fields__:
        got, want = getattr(decoded, name), getattr(frame, name)
        if isinstance(want, float):
            # raw/100 against raw·0.01: each within u·|v| of the truth, |v| < 2**23/100, so at
            # most 2·u·83886 = 1.9e-11 apart; 1e-9 is that with room, and 1e-7 below 1 LSB.
            assert got == pytest.approx(want, abs=1e-9), name
        else:
            assert got == want and type(got) is type(want), name


@settings(max_examples=400)
@given(FRAMES)
def test_round_trip_every_message(frame):
    msg = CODEC.encode(frame)
    assert not msg.is_extended_id and msg.dlc == 8 and len(msg.data) == 8
    assert msg.data[7] == frame_crc(msg.arbitration_id, msg.data[:7])
    decoded = CODEC.decode(msg)
    _assert_same(decoded, frame)
    assert CODEC.encode(decoded).data == msg.data


@settings(max_examples=400)
@given(FRAMES)
def test_bytes_and_values_agree_with_cantools(frame):
    msg = CODEC.encode(frame)
    message = CODEC.message(type(frame))
    values = message.decode(bytes(msg.data), decode_choices=False)
    for signal, value in values.items():
        if signal == "CRC":
            assert value == msg.data[7]
            continue
        ours = getattr(frame, signal_to_field(signal))
        assert value == pytest.approx(float(ours), abs=1e-9), signal
    assert message.encode(values, strict=True) == bytes(msg.data)


def test_known_bytes():
    msg = CODEC.encode(LoadCell(force_lbf=-12.34, counter=255, saturated=True, motors_running=True))
    assert msg.arbitration_id == 0x100
    # -1234 as 24-bit two's complement, counter, status bits 0b101, reserved, CRC
    assert msg.data[:7] == bytes([0x2E, 0xFB, 0xFF, 0xFF, 0x05, 0x00, 0x00])
    msg = CODEC.encode(Setpoint(setpoint_lbf=10.0, deadband_lbf=1.25))
    assert msg.arbitration_id == 0x080
    assert msg.data[:7] == bytes([0xE8, 0x03, 0x7D, 0x00, 0x01, 0x00, 0x00])


def test_cycle_times_and_ids_from_the_dbc():
    assert CODEC.cycle_time_s(LoadCell) == pytest.approx(0.1)
    assert CODEC.cycle_time_s(Setpoint) == pytest.approx(1.0)
    assert CODEC.cycle_time_s(ControllerStatus) == pytest.approx(1.0)
    assert CODEC.cycle_time_s(ValveCmd) is None
    assert CODEC.frame_type(0x101) is ValveCmd
    assert CODEC.frame_type(0x123) is None
    assert CODEC.field_range(ValveCmd, "estimate_lbf") == (-327.68, 327.67)
    assert load_codec() is CODEC


def _raw(frame_id: int, data7: bytes, *, crc: int | None = None, **kwargs) -> can.Message:
    data = bytes(data7) + bytes([frame_crc(frame_id, data7) if crc is None else crc])
    return can.Message(arbitration_id=frame_id, is_extended_id=False, data=data, **kwargs)


def _rejected(msg: can.Message) -> FrameError:
    with pytest.raises(FrameError) as info:
        CODEC.decode(msg)
    assert isinstance(info.value, ProtocolError) and isinstance(info.value, ValueError)
    return info.value


def test_unknown_id_names_the_known_ones():
    error = _rejected(_raw(0x123, bytes(7)))
    assert error.kind == "unknown_id" and error.frame_id == 0x123
    assert "0x123" in str(error) and "0x100 LoadCell" in str(error)


def test_extended_id_is_unknown_even_with_a_known_number():
    msg = _raw(0x100, bytes(7))
    msg.is_extended_id = True
    assert _rejected(msg).kind == "unknown_id"


def test_wrong_length_names_frame_and_expectation():
    msg = can.Message(arbitration_id=0x100, is_extended_id=False, data=bytes(5))
    error = _rejected(msg)
    assert error.kind == "length" and error.frame_name == "LoadCell"
    assert "LoadCell (0x100)" in str(error) and "5 data bytes" in str(error)
    assert "8 bytes" in str(error)


def test_remote_frame_is_a_length_error():
    msg = can.Message(arbitration_id=0x100, is_extended_id=False, is_remote_frame=True, dlc=8)
    assert _rejected(msg).kind == "length"


def test_bad_crc_names_both_values():
    good = CODEC.encode(LoadCell(force_lbf=1.0, counter=1))
    bad = good.data[7] ^ 0x01
    error = _rejected(_raw(0x100, good.data[:7], crc=bad))
    assert error.kind == "crc" and error.frame_name == "LoadCell"
    assert f"0x{bad:02X}" in str(error) and f"expected 0x{good.data[7]:02X}" in str(error)


def test_frame_under_another_id_fails_its_crc():
    good = CODEC.encode(LoadCell(force_lbf=1.0, counter=1))
    moved = can.Message(arbitration_id=0x101, is_extended_id=False, data=good.data)
    assert _rejected(moved).kind == "crc"


def test_value_outside_a_value_table_is_a_range_error():
    data7 = bytes([0, 0, 0, 0, 2, 0, 0])  # Setpoint.Mode = 2
    error = _rejected(_raw(0x080, data7))
    assert error.kind == "range" and "Mode = 2" in str(error) and "1: REGULATE" in str(error)


def test_value_outside_the_dbc_range_is_a_range_error():
    data7 = (10001).to_bytes(2, "little").rjust(4, b"\0") + bytes([1, 0, 0])  # deadband 100.01
    error = _rejected(_raw(0x080, data7))
    assert error.kind == "range" and "Deadband_lbf" in str(error) and "[0, 100] lbf" in str(error)


@pytest.mark.parametrize(
    "frame",
    [
        ValveCmd(fill=False, vent=False, mode=ValveMode.HOLD, echo_counter=0, estimate_lbf=400.0),
        ValveCmd(fill=True, vent=False, mode=ValveMode.HOLD, echo_counter=0, estimate_lbf=math.nan),
        ValveCmd(fill=False, vent=False, mode=ValveMode.HOLD, echo_counter=256, estimate_lbf=0.0),
        LoadCell(force_lbf=0.0, counter=1.5),
        Setpoint(setpoint_lbf=0.0, deadband_lbf=-1.0),
        Setpoint(setpoint_lbf=0.0, deadband_lbf=1.0, mode=7),
    ],
)
def test_encode_refuses_out_of_range_values(frame):
    with pytest.raises(FrameError) as info:
        CODEC.encode(frame)
    assert info.value.kind == "range"
    assert type(frame).__name__ in str(info.value)


def test_encode_refuses_foreign_objects():
    with pytest.raises(TypeError):
        CODEC.encode(object())


def test_a_dbc_that_does_not_match_the_frames_fails_at_load(tmp_path):
    from hil.paths import dbc_path

    text = dbc_path().read_text().replace("SG_ EchoCounter :", "SG_ EchoCount :")
    broken = tmp_path / "broken.dbc"
    broken.write_text(text)
    # The default mapping names the signal the DBC no longer has, and lists what it has.
    with pytest.raises(ConfigError, match=r"vbs\.toml: valve\.echo_counter: no signal "
                       r"'EchoCounter' in message ValveCmd; it has: Fill, Vent, Mode, EchoCount,"):
        load_codec(broken)
    with pytest.raises(ProtocolError, match="no such file; expected a DBC"):
        load_codec(tmp_path / "missing.dbc")


# --- bad input: random frames never crash the decoder ---------------------------------------

RANDOM_FRAMES = st.builds(
    lambda frame_id, extended, data, remote: can.Message(
        arbitration_id=frame_id if extended else frame_id & 0x7FF,
        is_extended_id=extended,
        is_remote_frame=remote,
        data=None if remote else data,
        dlc=len(data),
        check=False,
    ),
    frame_id=st.one_of(st.sampled_from([0x080, 0x100, 0x101, 0x700]), st.integers(0, 0x1FFFFFFF)),
    extended=st.booleans(),
    data=st.binary(max_size=8),
    remote=st.booleans(),
)


@settings(max_examples=1000)
@given(RANDOM_FRAMES)
def test_random_frames_decode_or_raise_a_frame_error(msg):
    try:
        frame = CODEC.decode(msg)
    except FrameError as error:
        assert error.kind in KINDS
        assert str(error)
    else:
        assert CODEC.encode(frame).arbitration_id == msg.arbitration_id


@settings(max_examples=1000)
@given(st.sampled_from([0x080, 0x100, 0x101, 0x700]), st.binary(min_size=8, max_size=8))
def test_random_payloads_of_known_ids_fail_exactly_when_the_crc_is_wrong(frame_id, data):
    msg = can.Message(arbitration_id=frame_id, is_extended_id=False, data=data)
    crc_ok = data[7] == frame_crc(frame_id, data[:7])
    try:
        CODEC.decode(msg)
    except FrameError as error:
        assert error.kind == ("range" if crc_ok else "crc")
    else:
        assert crc_ok
