"""The stub's heartbeat has no gap longer than its period, idle, running or in between.

The node's logic runs on a simulated wall clock (``now`` is an argument): the test steps it as the
node's own loop would, so the bound it asserts is the design's (one heartbeat period plus the
step), not a wall-clock measurement.
"""

from __future__ import annotations

import numpy as np
import pytest

from firmware_stub.controllers import make_estimator
from firmware_stub.node import ControllerLogic
from hil.checks import DEFAULT_LIMITS
from hil.protocol import HEARTBEAT_S, WATCHDOG_S, ControllerStatus, LoadCell, load_codec

CODEC = load_codec()
STATUS_ID = CODEC.frame_id(ControllerStatus)
TICK_S = 0.01  # how often the simulated node loop looks at its timers
CYCLE_S = 0.1  # the DBC's LoadCell cycle
LIMIT_S = DEFAULT_LIMITS["timing.heartbeat_period_max_s"].bound  # 1.5 s, docs/checks.md


def _heartbeat_times(logic: ControllerLogic, loadcells_at: list[float], end_s: float) -> list:
    """Run ``logic`` to ``end_s``; LoadCell frames at ``loadcells_at``; return status times."""
    times, pending, counter = [], sorted(loadcells_at), 0
    for step in range(round(end_s / TICK_S) + 1):
        now = step * TICK_S
        out = logic.on_tick(now)
        while pending and pending[0] <= now + 1e-9:
            pending.pop(0)
            msg = CODEC.encode(LoadCell(force_lbf=10.0, counter=counter))
            counter = (counter + 1) & 0xFF
            out += logic.on_message(msg, now)
        times += [now for msg in out if msg.arbitration_id == STATUS_ID]
    return times


def _logic() -> ControllerLogic:
    return ControllerLogic(make_estimator("kf", dt_s=CYCLE_S), deadband_lbf=1.25,
                           setpoint_lbf=10.0, codec=CODEC, now=0.0)


def _max_gap(times: list[float], start_s: float, end_s: float) -> float:
    return float(np.diff([start_s, *times, end_s]).max())


def test_the_design_margin_is_inside_the_limit():
    assert HEARTBEAT_S + CYCLE_S < LIMIT_S


# The first LoadCell lands anywhere in the idle heartbeat's period: just after one, midway, or
# just before the next was due (the worst case before the fix: 1.0 + 0.9 s).
@pytest.mark.parametrize("phase_s", [0.02, 0.33, 0.5, 0.77, 0.95, 0.99])
def test_no_heartbeat_gap_longer_than_a_period_when_loadcells_start(phase_s):
    first = 1.0 + phase_s  # after the first idle heartbeat at 1.0 s
    loadcells = [first + k * CYCLE_S for k in range(40)]
    times = _heartbeat_times(_logic(), loadcells, end_s=loadcells[-1])
    assert times[0] == pytest.approx(1.0)  # idle
    gap = _max_gap(times, 0.0, loadcells[-1])
    assert gap <= HEARTBEAT_S + TICK_S + 1e-9, (gap, times)
    assert gap < LIMIT_S
    assert first == pytest.approx(min(times[1:], key=lambda t: abs(t - first)))  # and with it


@pytest.mark.parametrize("phase_s", [0.05, 0.5, 0.95])
def test_no_heartbeat_gap_longer_than_a_period_when_loadcells_come_back(phase_s):
    # 1 s of frames, a pause that trips the watchdog, then frames again at an arbitrary phase
    # of the idle heartbeat (and of the every-10th count).
    before = [0.3 + k * CYCLE_S for k in range(13)]
    back_at = before[-1] + WATCHDOG_S + 1.0 + phase_s
    after = [back_at + k * CYCLE_S for k in range(40)]
    logic = _logic()
    times = _heartbeat_times(logic, before + after, end_s=after[-1])
    assert logic.stats().watchdog_trips == 1
    gap = _max_gap(times, 0.0, after[-1])
    assert gap <= HEARTBEAT_S + TICK_S + 1e-9, (gap, times)
    assert back_at == pytest.approx(min(times, key=lambda t: abs(t - back_at)))
