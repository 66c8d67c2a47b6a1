"""Figs. 9-12: the closed loop at the paper's four deadbands, for both controllers.

The paper's field result: the moving average holds ±7 and ±5 lbf and fails below (at ±1.25 it
overshoots and oscillates continuously, cycling the valves and burning gas); the Kalman filter
holds all four, ±1.25 included, with little or no overshoot. Judged on the true plant force,
which the paper could not see.

The moving-average rows characterise the firmware stub (marked ``stub``: skipped when the
controller under test is external). The Kalman rows are the requirement a board must meet:
with ``--hil-controller external`` they run against it.
"""

from __future__ import annotations

import pytest

from hil.checks import Outcome

MA = pytest.mark.stub


@pytest.mark.parametrize("controller, deadband_lbf", [
    pytest.param("ma", 7.0, marks=MA),
    pytest.param("ma", 5.0, marks=MA),
    ("kf", 7.0),
    ("kf", 5.0),
    ("kf", 2.5),
    ("kf", 1.25),
])
def test_holds_the_band(hil_run, controller, deadband_lbf):
    result = hil_run("paper-step", controller=controller, deadband_lbf=deadband_lbf)
    assert result.passed, result.summary()
    # Figs. 11-12: "once the controlled response reaches a deadband it does not overshoot".
    assert result.check("stability.max_overshoot_lbf", at_most=0.5)


@MA
@pytest.mark.parametrize("deadband_lbf", [2.5, 1.25])
def test_moving_average_limit_cycles_below_5_lbf(hil_run, deadband_lbf):
    result = hil_run("paper-step", controller="ma", deadband_lbf=deadband_lbf)
    assert not result.passed
    cycling = result.check("stability.limit_cycle_segments")
    assert cycling.outcome is Outcome.FAIL and cycling.value >= 2, cycling.summary()
    assert result.check("stability.max_overshoot_lbf").outcome is Outcome.FAIL
    # The bench and the bus were fine: only the controller is to blame.
    assert result.check("timing.missed_replies")
    assert result.check("valves.interlock_violations")


@MA
def test_moving_average_at_1_25_lbf_cycles_the_valves_and_burns_gas(hil_run):
    # Fig. 10: "rapid cycling of the solenoid valves ... wasted gas".
    result = hil_run("paper-step", controller="ma", deadband_lbf=1.25)
    assert not result.check("valves.max_opens_per_min")  # over 10 a minute
    assert not result.check("gas.waste_ratio", at_most=4.0)  # over 4x the ideal air
