"""The session's bus is tried once, before the first test: no adapter is one clear session
error, not the same traceback once per test (issue 10: the README's real-board command printed
1524 lines); and the plugin reads the bench config."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import QUIET, run
from test_real_board_doc import board  # noqa: F401  (a fixture)

pytest_plugins = ["pytester"]

ROOT = Path(__file__).resolve().parents[2]

TWO_RUNS = """
def test_one(hil_run):
    hil_run("paper-step", duration_s=1)

def test_two(hil_run):
    hil_run("paper-step", duration_s=1)

def test_not_hil():
    pass
"""


def _no_can0() -> None:
    if Path("/sys/class/net/can0").exists():
        pytest.skip("this machine has a can0: the missing-adapter case cannot be made here")


def test_the_readme_real_board_command_without_an_adapter_is_one_error():
    _no_can0()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("CAN_", "VBS_HIL"))}
    env["VBS_HIL_CONFIG"] = "none"
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "tests/hil", "--hil-bus", "socketcan:can0",
         "--hil-controller", "external", "--hil-realtime", "-p", "no:randomly", *QUIET],
        cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)
    output = result.stdout + result.stderr
    assert result.returncode == pytest.ExitCode.USAGE_ERROR, output
    assert output.count("the bench's bus cannot be opened") == 1, output
    assert "socketcan:can0" in output and "Traceback" not in output
    assert " passed" not in output and " failed" not in output  # no test ran at all
    assert len(output.splitlines()) < 40, output  # was 1524 lines


def test_a_session_without_bench_tests_does_not_need_the_bus(pytester):
    _no_can0()
    pytester.makepyfile("def test_plain():\n    pass\n")
    run(pytester, "--hil-bus", "socketcan:can0").assert_outcomes(passed=1)


def test_the_bench_config_gives_the_session_its_bus(pytester, monkeypatch):
    _no_can0()
    monkeypatch.delenv("VBS_HIL_CONFIG", raising=False)
    pytester.makepyfile(TWO_RUNS)
    (pytester.path / "vbs-hil.toml").write_text('controller = "external"\nclock = "realtime"\n'
                                                '[bus]\nspec = "socketcan:can0"\n')
    result = run(pytester)
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    text = "\n".join(result.outlines + result.errlines)
    assert text.count("the bench's bus cannot be opened") == 1
    # The command line still wins over the file: a virtual bus and the stub, both tests pass.
    result = run(pytester, "--hil-bus", "virtual", "--hil-controller", "kf", "--hil-fast")
    result.assert_outcomes(passed=3)
    result.stdout.fnmatch_lines([f"hil: bench config {pytester.path / 'vbs-hil.toml'}"])


def test_the_bench_configs_limits_reach_every_run(pytester, monkeypatch):
    monkeypatch.delenv("VBS_HIL_CONFIG", raising=False)
    pytester.makepyfile("""
def test_limits(hil_run):
    result = hil_run("paper-step", duration_s=1)
    assert str(result.check("valves.max_opens_per_min").limit) == "<= 33"
""")
    (pytester.path / "vbs-hil.toml").write_text('[limits]\n"valves.max_opens_per_min" = 33\n')
    run(pytester).assert_outcomes(passed=1)


def test_a_bad_bench_config_stops_the_session_naming_file_and_key(pytester, monkeypatch):
    monkeypatch.delenv("VBS_HIL_CONFIG", raising=False)
    pytester.makepyfile("def test_plain():\n    pass\n")
    (pytester.path / "vbs-hil.toml").write_text('clock = "sometimes"\n')
    result = run(pytester)
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*vbs-hil.toml: clock: got 'sometimes'*"])


def test_the_bench_configs_dbc_reaches_every_run(pytester, monkeypatch):
    # hil run and hil config read the file's dbc and mapping: the session must speak them too,
    # not pass on the fixture protocol while the board's DBC is never exercised.
    from hil.paths import fixtures_dir

    monkeypatch.delenv("VBS_HIL_CONFIG", raising=False)
    for name in ("vbs-alt.dbc", "vbs-alt.toml"):
        (pytester.path / name).write_bytes((fixtures_dir() / name).read_bytes())
    pytester.makepyfile("""
def test_protocol(hil_run):
    result = hil_run("paper-step", duration_s=2)
    assert result.report["protocol"]["dbc"].endswith("vbs-alt.dbc"), result.report["protocol"]
""")
    (pytester.path / "vbs-hil.toml").write_text('dbc = "vbs-alt.dbc"\nmapping = "vbs-alt.toml"\n')
    run(pytester).assert_outcomes(passed=1)


OPENED = """
def test_opened(hil_run):
    result = hil_run("paper-step", duration_s=1)
    opened = result.report["bus"]["opened"]
    print("OPENED", opened["interface"], opened["bitrate"], sorted(opened["options"]))
"""


def test_the_bench_configs_bus_keywords_stay_off_another_bus(pytester, monkeypatch):
    # A PCAN adapter's 800 kbit/s and driver option, in the file, reached --hil-bus slcan-pty:
    # every test failed on slcan's "Invalid bitrate".
    pytest.importorskip("serial")
    monkeypatch.delenv("VBS_HIL_CONFIG", raising=False)
    pytester.makepyfile(OPENED)
    (pytester.path / "vbs-hil.toml").write_text(
        '[bus]\nspec = "pcan:PCAN_USBBUS1"\nbitrate = 800000\n[bus.options]\nf_clock_mhz = 80\n')
    result = run(pytester, "--hil-bus", "slcan-pty", "-s")
    result.assert_outcomes(passed=1)
    result.stdout.fnmatch_lines(["*OPENED slcan None *"])
    assert "f_clock_mhz" not in result.stdout.str()


@pytest.mark.wallclock
def test_a_hil_bus_bitrate_beats_the_bench_configs_for_that_bus(pytester, monkeypatch,
                                                                board):  # noqa: F811
    monkeypatch.delenv("VBS_HIL_CONFIG", raising=False)
    pytester.makepyfile(OPENED)
    (pytester.path / "vbs-hil.toml").write_text(
        f'[bus]\nspec = "slcan:{board}"\nbitrate = 500000\n[bus.options]\nrtscts = false\n')
    result = run(pytester, "--hil-bus", f"slcan:{board}@250000", "--hil-controller",
                 "external", "--hil-realtime", "-s")
    # The same adapter: its own option still applies, the bit rate is the one asked for.
    result.stdout.fnmatch_lines(["*OPENED slcan 250000 ['rtscts', *"])
