"""Markers name what a test needs of the bench: skipped, with the reason, where it is missing."""

from __future__ import annotations

import pytest
from conftest import run

pytest_plugins = ["pytester"]

MARKED = """
import pytest

@pytest.mark.realtime
def test_needs_realtime():
    pass

@pytest.mark.hardware
def test_needs_an_adapter(hil_bus):
    assert "loop://" in hil_bus.channel_info

@pytest.mark.vcan
def test_needs_vcan():
    pass

@pytest.mark.stub
def test_needs_the_stub():
    pass

def test_uses_the_bench(hil_run, request):
    assert request.node.get_closest_marker("hil") is not None
    assert hil_run("paper-step", controller="kf", deadband_lbf=5.0, duration_s=70).passed
"""


@pytest.fixture
def marked(pytester, monkeypatch):
    monkeypatch.delenv("VBS_REQUIRE_VCAN", raising=False)
    monkeypatch.setenv("VBS_VCAN_CHANNEL", "vcan-not-here")  # missing even in the guest stage
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", str(pytester.path))  # no ~/can.conf
    monkeypatch.setenv("COLUMNS", "400")  # skip reasons in full on the -v lines
    pytester.makepyfile(test_marked=MARKED)
    return pytester


def outcomes(result) -> dict[str, str]:
    out = {}
    for line in result.stdout.lines:
        for word in ("PASSED", "SKIPPED", "FAILED", "ERROR"):
            if line.startswith("test_marked.py::") and f" {word}" in line:
                out[line.split("::")[1].split()[0]] = word
    return out


def test_the_fast_simulated_bench_skips_what_it_lacks_with_the_reason(marked):
    result = run(marked, "-v", "--strict-markers")
    result.assert_outcomes(passed=2, skipped=3)
    result.stdout.fnmatch_lines_random([
        "*::test_needs_realtime SKIPPED (needs the real-time clock: run with --hil-realtime *",
        "*::test_needs_an_adapter SKIPPED (needs a real CAN adapter: --hil-bus names none *",
        "*::test_needs_vcan SKIPPED (needs SocketCAN vcan-not-here: no SocketCAN vcan-not-here "
        "here (*); run `make test-vcan`)*",
        "*::test_needs_the_stub PASSED*",
        "*::test_uses_the_bench PASSED*",
    ])


def test_an_external_controller_skips_the_stub_tests_and_needs_a_bus(marked):
    result = run(marked, "-v", "--hil-controller", "external")
    result.stdout.fnmatch_lines_random([
        "*::test_needs_the_stub SKIPPED (characterises the firmware stub's own controllers; the "
        "controller under test is external (--hil-controller external))*",
        "*::test_uses_the_bench SKIPPED (no bench: --hil-controller external needs the bus the "
        "board is on: --hil-bus SPEC (e.g. socketcan:can0) or python-can's configuration)*",
    ])


def test_the_features_the_options_bring_are_not_skipped(marked, monkeypatch):
    monkeypatch.setenv("VBS_REQUIRE_VCAN", "1")  # the guest stage: a missing vcan0 must fail
    result = run(marked, "-v", "--hil-realtime", "--hil-bus", "serial:loop://",
                 "-k", "not uses_the_bench")
    assert outcomes(result) == {"test_needs_realtime": "PASSED",
                                "test_needs_an_adapter": "PASSED",
                                "test_needs_vcan": "PASSED", "test_needs_the_stub": "PASSED"}


def test_bench_tests_can_be_left_out_by_marker(marked):
    result = run(marked, "-v", "-m", "not hil and not realtime and not hardware and not vcan")
    assert outcomes(result) == {"test_needs_the_stub": "PASSED"}
