"""hil.bus: the spec format, python-can's own configuration, and errors that say what to do."""

from __future__ import annotations

import errno
import os
import socket
import time
import uuid

import can
import can.interfaces
import pytest
from serial.tools import list_ports

from hil.bus import BusSpec, BusSpecError, open_bus, parse_bus_spec
from hil.bus.open import VCAN_COMMANDS, _explain
from hil.errors import BusError, BusUnavailableError, ConfigError

VCAN0 = [line.format(name="vcan0") for line in VCAN_COMMANDS]


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("virtual:hil", BusSpec("virtual", "hil", None)),
        ("socketcan:vcan0", BusSpec("socketcan", "vcan0", None)),
        ("slcan:/dev/ttyACM0@500000", BusSpec("slcan", "/dev/ttyACM0", 500_000)),
        ("slcan:/dev/ttyACM0@500k", BusSpec("slcan", "/dev/ttyACM0", 500_000)),
        ("pcan:PCAN_USBBUS1@1M", BusSpec("pcan", "PCAN_USBBUS1", 1_000_000)),
        ("udp_multicast:239.74.163.2", BusSpec("udp_multicast", "239.74.163.2", None)),
        ("udp_multicast:ff15:7079::1", BusSpec("udp_multicast", "ff15:7079::1", None)),
        ("virtual", BusSpec("virtual", None, None)),
        (" virtual:hil ", BusSpec("virtual", "hil", None)),
    ],
)
def test_parse_bus_spec(spec, expected):
    assert parse_bus_spec(spec) == expected


def test_spec_round_trips_through_str():
    for text in ("virtual:hil", "slcan:/dev/ttyACM0@500000", "virtual"):
        assert str(parse_bus_spec(text)) == text


@pytest.mark.parametrize("spec", ["", "   ", ":vcan0", "socketcan:", "slcan:/dev/x@fast", "a b:c"])
def test_malformed_spec_says_what_the_format_is(spec):
    with pytest.raises(BusSpecError) as info:
        parse_bus_spec(spec)
    assert "interface[:channel][@bitrate]" in str(info.value)
    assert "virtual:hil" in str(info.value)
    # callers may catch it as a bus error or as a user's configuration error
    assert isinstance(info.value, BusError) and isinstance(info.value, ConfigError)
    assert isinstance(info.value, ValueError)
    with pytest.raises(BusSpecError):
        open_bus(spec)


def test_open_virtual_bus_and_exchange_a_frame():
    name = f"hil-bus-{uuid.uuid4().hex[:8]}"
    with open_bus(f"virtual:{name}") as a, open_bus(f"virtual:{name}") as b:
        a.send(can.Message(arbitration_id=0x100, is_extended_id=False, data=b"\x01\x02"))
        got = b.recv(1.0)
    assert got is not None and got.arbitration_id == 0x100 and bytes(got.data) == b"\x01\x02"


@pytest.fixture
def clean_python_can_config(tmp_path, monkeypatch):
    """No CAN_* variables and a HOME of our own, so ~/can.conf is the one the test writes."""
    for key in list(os.environ):
        if key.startswith("CAN_"):
            monkeypatch.delenv(key)
    if os.path.exists("/etc/can.conf"):
        pytest.skip("/etc/can.conf exists on this machine and would be read too")
    monkeypatch.setenv("HOME", str(tmp_path))
    return tmp_path


def test_no_spec_defers_to_environment_variables(clean_python_can_config, monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from-env")
    with open_bus() as bus:
        assert bus.channel_info == "Virtual bus channel from-env"


def test_no_spec_defers_to_can_conf_and_its_contexts(clean_python_can_config):
    (clean_python_can_config / "can.conf").write_text(
        "[default]\ninterface = virtual\nchannel = from-file\n\n"
        "[bench]\ninterface = virtual\nchannel = bench-section\n"
    )
    with open_bus() as bus:
        assert bus.channel_info == "Virtual bus channel from-file"
    with open_bus(config_context="bench") as bus:
        assert bus.channel_info == "Virtual bus channel bench-section"


def test_no_spec_and_no_configuration_says_how_to_configure(clean_python_can_config):
    with pytest.raises(BusUnavailableError) as info:
        open_bus()
    text = str(info.value)
    assert "~/can.conf" in text and "CAN_INTERFACE" in text and "CAN_CHANNEL" in text
    assert "virtual:hil" in text


def test_unknown_interface_lists_the_ones_python_can_knows():
    with pytest.raises(BusUnavailableError) as info:
        open_bus("nosuchbus:x")
    text = str(info.value)
    assert "'nosuchbus'" in text
    for name in can.interfaces.VALID_INTERFACES:
        assert name in text


def test_unknown_interface_from_the_environment_too(clean_python_can_config, monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "nosuchbus")
    with pytest.raises(BusUnavailableError, match="python-can has no interface 'nosuchbus'"):
        open_bus()


def _kernel_has_can() -> bool:
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError:
        return False
    return True


def test_socketcan_without_the_device_says_how_to_make_vcan0():
    channel = "vcan0" if not _kernel_has_can() else f"hilno{uuid.uuid4().hex[:4]}"
    with pytest.raises(BusUnavailableError) as info:
        open_bus(f"socketcan:{channel}")
    text = str(info.value)
    if _kernel_has_can():
        assert "[Errno 19]" in text and channel in text
        for command in VCAN0:
            assert command in text
    else:
        # modprobe cannot load what the kernel was built without (issue 10): no vcan recipe,
        # but the guest stage that has one and the buses that need none.
        assert "no SocketCAN" in text and "[Errno 97]" in text
        assert "modprobe vcan" not in text and "make test-vcan" in text
    for alternative in ("virtual:", "slcan-pty", "udp_multicast:", "network namespace"):
        assert alternative in text


def test_socketcan_no_such_device_message():
    # Errno 19 as python-can raises it where the kernel has CAN but no such interface
    error = OSError(errno.ENODEV, "No such device")
    explained = _explain("socketcan:vcan0", "socketcan", "vcan0", error)
    assert isinstance(explained, BusUnavailableError)
    text = str(explained)
    assert "no CAN network device named vcan0" in text and "[Errno 19]" in text
    for command in VCAN0:
        assert command in text
    named = str(_explain("socketcan:vcan3", "socketcan", "vcan3", error))
    assert "sudo ip link add dev vcan3 type vcan" in named


def test_missing_serial_device_lists_the_ports_that_exist():
    with pytest.raises(BusUnavailableError) as info:
        open_bus("slcan:/dev/ttyHILNOSUCH0@500000")
    text = str(info.value)
    assert "no serial device /dev/ttyHILNOSUCH0" in text
    ports = list_ports.comports()
    if ports:
        for port in ports:
            assert port.device in text
    else:
        assert "finds no serial ports" in text
    assert "firmware-stub --slcan-pty" in text


def test_a_driver_that_is_not_installed_names_the_cause():
    with pytest.raises(BusUnavailableError) as info:
        open_bus("pcan:PCAN_USBBUS1")
    assert str(info.value).startswith("pcan:PCAN_USBBUS1: cannot open the bus:")
    assert info.value.__cause__ is not None


@pytest.mark.wallclock
def test_slcan_opens_without_python_cans_two_second_sleep():
    from firmware_stub.slcan_device import SlcanPtyBus

    device = SlcanPtyBus()
    try:
        started = time.monotonic()
        host = open_bus(f"slcan:{device.device_path}@500000")
        elapsed = time.monotonic() - started
        host.shutdown()
    finally:
        device.shutdown()
    assert elapsed < 1.0  # python-can's default sleep_after_open is 2 s


def test_a_multicast_bus_that_cannot_be_isolated_is_refused_and_shut_down():
    # A bus that is not python-can's UdpMulticastBus as hil.bus.multicast knows it (another
    # python-can's layout): refused rather than used hearing every group on the host.
    from hil.bus.multicast import isolate

    bus = can.Bus(interface="virtual", channel=f"hil-bus-{uuid.uuid4().hex[:8]}")
    with pytest.raises(BusUnavailableError, match="cannot isolate"):
        isolate(bus, "udp_multicast:239.74.163.2")
    assert bus._is_shutdown
