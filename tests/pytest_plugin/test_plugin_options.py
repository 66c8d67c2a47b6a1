"""The ``hil`` options: on the command line and in the ini file, checked before any test runs."""

from __future__ import annotations

import pytest
from conftest import run

pytest_plugins = ["pytester"]

SHOW = """
def test_show(hil_options):
    print("OPTIONS", hil_options)
"""


def test_the_plugin_loads_from_its_entry_point(pytester):
    from importlib.metadata import entry_points

    assert [e.value for e in entry_points(group="pytest11") if e.name == "vbs_hil"] == [
        "hil.pytest_plugin"]
    pytester.makepyfile(SHOW)
    assert run(pytester, "-p", "no:vbs_hil").ret == pytest.ExitCode.TESTS_FAILED
    run(pytester).assert_outcomes(passed=1)


def test_help_lists_the_hil_group(pytester):
    result = run(pytester, "--help")
    result.stdout.fnmatch_lines(["*vbs-hil bench*", "*--hil-bus=SPEC*", "*--hil-controller*",
                                 "*--hil-fast*", "*--hil-realtime*", "*--hil-seed=N*",
                                 "*--hil-out=DIR*", "*--hil-dashboard*", "*hil_bus (string)*",
                                 "*hil_clock (string)*"])


@pytest.mark.parametrize("args, message", [
    (["--hil-bus", "socketcan:"], "*--hil-bus / hil_bus: bus spec 'socketcan:'*the format is*"),
    (["--hil-controller", "pid"], "*--hil-controller / hil_controller: got 'pid'; expected one "
                                  "of ma, kf, external*"),
    (["--hil-seed", "-3"], "*--hil-seed / hil_seed: got -3; expected a number >= 0*"),
    (["--hil-seed", "many"], "*--hil-seed / hil_seed: got 'many'*"),
    (["--hil-fast", "--hil-realtime"], "*--hil-fast and --hil-realtime exclude each other*"),
])
def test_a_bad_option_is_a_usage_error(pytester, args, message):
    pytester.makepyfile(SHOW)
    result = run(pytester, *args)
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines([message])


def test_a_bad_ini_value_is_a_usage_error(pytester):
    pytester.makeini("[pytest]\nhil_clock = sometimes\n")
    pytester.makepyfile(SHOW)
    result = run(pytester)
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*hil_clock: got 'sometimes'; expected fast*or realtime*"])


def test_ini_settings_apply_and_the_command_line_wins(pytester):
    pytester.makeini("[pytest]\nhil_controller = ma\nhil_seed = 7\nhil_clock = realtime\n"
                     "hil_bus = slcan-pty\nhil_out = artefacts\n")
    pytester.makepyfile(SHOW)
    result = run(pytester, "-s")
    result.stdout.fnmatch_lines([
        "hil: bus slcan-pty; controller ma; clock realtime (wall clock); seed 7",
        f"hil: artefacts under {pytester.path / 'artefacts'}",
        "*OPTIONS HilOptions(bus='slcan-pty', controller='ma', clock='realtime', seed=7, *",
    ])
    result = run(pytester, "-s", "--hil-controller", "kf", "--hil-seed", "2", "--hil-fast",
                                "--hil-bus", "virtual")
    result.stdout.fnmatch_lines([
        "hil: bus virtual; controller kf; clock fast (simulated time); seed 2"])


def test_the_header_shows_the_defaults(pytester):
    pytester.makepyfile(SHOW)
    result = run(pytester)
    result.stdout.fnmatch_lines([
        "hil: bus in-process virtual bus, a channel per run; controller each test's own "
        "(stub ma/kf); clock fast (simulated time); seed 0",
        "hil: artefacts in each test's tmp_path*"])
