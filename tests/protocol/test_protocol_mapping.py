"""The mapping file: the default reproduces fixtures/vbs.dbc, and every mistake is one line that
names the file, the key and what the DBC has."""

from __future__ import annotations

import subprocess
import sys

import pytest

from hil.errors import ConfigError
from hil.paths import fixtures_dir
from hil.protocol import LoadCell, Setpoint, ValveCmd, load_codec

DEFAULT = (fixtures_dir() / "vbs.toml").read_text()


def _mapping(tmp_path, text, dbc=None):
    path = tmp_path / "mine.toml"
    path.write_text(text)
    return load_codec(dbc, path)


def test_default_mapping_is_the_dbc_own_protocol():
    codec = load_codec()
    assert codec.reply_contract == "echo" and codec.counter_modulus(LoadCell) == 256
    assert all(codec.uses_fast_path(t) for t in (LoadCell, ValveCmd, Setpoint))


def test_a_missing_message_names_it_and_lists_the_dbc(tmp_path):
    with pytest.raises(ConfigError) as error:
        _mapping(tmp_path, DEFAULT.replace('message = "ValveCmd"', 'message = "Valves"'))
    text = str(error.value)
    assert "mine.toml: valve.message: no message 'Valves' in the DBC; it has: " in text
    assert "LoadCell (0x100)" in text and "ControllerStatus (0x700)" in text
    assert "\n" not in text


def test_a_missing_signal_names_it_and_lists_the_message(tmp_path):
    with pytest.raises(ConfigError, match=r"loadcell\.force: no signal 'Force' in message "
                       r"LoadCell; it has: Force_lbf, Counter, Saturated, SensorFault, "
                       r"MotorsRunning, CRC"):
        _mapping(tmp_path, DEFAULT.replace('force = "Force_lbf"', 'force = "Force"'))


@pytest.mark.parametrize(("change", "match"), [
    (('scheme = "crc8-sae-j1850"', 'scheme = "crc32"'),
     r"integrity\.scheme: expected one of none, crc8-sae-j1850, crc, e2e-p1, e2e-p2"),
    (('reply = "echo"', 'reply = "sometimes"'), r"contract\.reply: expected one of echo"),
    (('echo_counter = "EchoCounter"\n', ''), r"reply = \"echo\" needs \[valve\] echo_counter"),
    (('fill = "Fill"\n', ''), r"valve\.fill: missing: fill and vent signals, or one command"),
    (('signal = "CRC"', 'signal = "Saturated"'), r"a CRC signal must be 8 or 16 bits"),
    (('counter = "Counter"\nsaturated', 'counter = "Force_lbf"\nsaturated'),
     r"already plays force"),
    (('[status]', '[statuss]'), r"statuss: unknown table"),
    (('counter = "Counter"\nsaturated', 'saturated'), r"echoes a counter, but \[loadcell\]"),
])
def test_mistakes_are_named(tmp_path, change, match):
    old, new = change
    assert old in DEFAULT
    with pytest.raises(ConfigError, match=match):
        _mapping(tmp_path, DEFAULT.replace(old, new, 1))


def test_optional_tables_may_go(tmp_path):
    text = DEFAULT.split("[setpoint]")[0].replace('reply = "echo"', 'reply = "any"')
    codec = _mapping(tmp_path, text)
    assert not codec.has(Setpoint) and codec.reply_contract == "any"


def test_hil_run_exits_3_with_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(DEFAULT.replace('force = "Force_lbf"', 'force = "Force"'))
    done = subprocess.run(
        [sys.executable, "-m", "hil", "run", "--no-dashboard", "--duration", "1",
         "--mapping", str(bad), "--out", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=120)
    assert done.returncode == 3, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.toml: loadcell.force: no signal 'Force'" in lines[0]
    assert "Traceback" not in done.stderr
    assert not (tmp_path / "out").exists()


def test_firmware_stub_refuses_a_bad_mapping_in_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(DEFAULT.replace('message = "LoadCell"', 'message = "Load"'))
    done = subprocess.run(
        [sys.executable, "-m", "firmware_stub", "--bus", "virtual:x", "--mapping", str(bad)],
        capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0 and "no message 'Load'" in done.stderr
