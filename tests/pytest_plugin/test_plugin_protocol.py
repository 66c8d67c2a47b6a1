"""``--hil-dbc``/``--hil-mapping``: the session's tests run over the user's DBC, and a mapping
that does not fit the DBC is one usage error before any test runs."""

from __future__ import annotations

import pytest
from conftest import run

from hil.paths import fixtures_dir

pytest_plugins = ["pytester"]

ALT = ["--hil-dbc", str(fixtures_dir() / "vbs-alt.dbc"),
       "--hil-mapping", str(fixtures_dir() / "vbs-alt.toml")]

TEST = """
def test_paper_step(hil_run):
    result = hil_run("paper-step", controller="kf", deadband_lbf=5.0, duration_s=70)
    assert result.report["protocol"]["mapping"].endswith("vbs-alt.toml")
    assert result.passed, result.summary()
"""


def test_a_session_over_the_alt_dbc(pytester):
    pytester.makepyfile(TEST)
    run(pytester, *ALT).assert_outcomes(passed=1)


def test_a_mapping_that_does_not_fit_is_one_usage_error(pytester):
    pytester.makepyfile(TEST)
    result = run(pytester, "--hil-dbc", str(fixtures_dir() / "vbs.dbc"),
                 "--hil-mapping", str(fixtures_dir() / "vbs-alt.toml"))
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(
        ["*--hil-dbc / --hil-mapping: *vbs-alt.toml: loadcell.message: no message "
         "'BallastForce' in the DBC; it has: Setpoint (0x080), LoadCell (0x100)*"])
