"""Figs. 7-8: a recorded log played back to the controller (the paper's LCM playback, over CAN).

``fixtures/logs/paper-step-field-kf.log`` is a recording of a mission (made by
``fixtures/logs/make_logs.py``): the bench's LoadCell frames with the field plant's motor
interference, the mission's Setpoint frames, and the answers of the stub's Kalman controller.
The bench and mission frames are played to the controller under test with python-can's
``LogReader`` (and ``MessageSync`` in real time); the controller's answers are judged. A log holds
no true force: the reference is a zero-phase (centred) average of the logged force.
"""

from __future__ import annotations

import importlib.util

import can
import numpy as np
import pytest
from paper_signals import MA_DELAY_S, centred_average, lag_s

from hil.paths import fixtures_dir
from hil.protocol import Setpoint, ValveCmd, load_codec

LOGS = fixtures_dir() / "logs"
LOG = LOGS / "paper-step-field-kf.log"
STEP_WINDOW_S = 6.5


@pytest.fixture(scope="module")
def recording() -> list[can.Message]:
    return list(can.LogReader(str(LOG)))


@pytest.fixture
def replay(hil_link, recording):
    """Play the recording to a controller; return the playback."""

    def play(controller: str):
        with hil_link(controller, deadband_lbf=2.5) as link:
            return link.play(recording)

    return play


def step_windows(recording: list[can.Message]) -> list[tuple[float, float]]:
    codec = load_codec()
    sp_id = codec.frame_id(Setpoint)
    t0 = recording[0].timestamp
    points = [(m.timestamp - t0, codec.decode(m).setpoint_lbf)
              for m in recording if m.arbitration_id == sp_id]
    steps = [t for (t, v), (_, before) in zip(points[1:], points, strict=False) if v != before]
    assert steps, "the log has no setpoint step"
    return [(t, t + STEP_WINDOW_S) for t in steps]


def estimate_lag(playback, recording) -> float:
    reference = centred_average(playback.force_lbf, 21)
    return lag_s(playback.t_s, reference, playback.estimate_lbf, step_windows(recording))


def test_the_controller_answers_every_logged_frame_without_lag(replay, recording, hil_measure):
    playback = replay("kf")
    assert playback.frames == 1200
    assert hil_measure("playback.missed_replies", playback.missed, "count", at_most=0)
    assert hil_measure("playback.unmatched_replies", playback.unmatched_replies, "count",
                       at_most=0, detail="ValveCmd frames echoing no LoadCell counter")
    assert hil_measure("valves.interlock_violations", playback.interlock_violations, "count",
                       at_most=0, detail="answers opening fill and vent together")
    lag = estimate_lag(playback, recording)
    assert hil_measure("estimate.lag_s", abs(lag), "s", at_most=0.3,
                       detail=f"lag {lag:.2f} s on the logged steps")


@pytest.mark.stub
def test_the_kalman_estimate_leads_the_moving_average(replay, recording, hil_measure):
    # Fig. 8: "the Kalman filter estimate produces a state estimate ahead of the moving average".
    lead = estimate_lag(replay("ma"), recording) - estimate_lag(replay("kf"), recording)
    assert hil_measure("estimate.lead_error_s", abs(lead - MA_DELAY_S), "s", at_most=0.15,
                       detail=f"the Kalman estimate leads by {lead:.2f} s (eq. 1: 0.95 s)")


@pytest.mark.stub
def test_replaying_the_log_through_its_own_controller_reproduces_its_commands(replay, recording):
    codec = load_codec()
    recorded = [codec.decode(m) for m in recording if m.arbitration_id == codec.frame_id(ValveCmd)]
    playback = replay("kf")
    replayed = list(zip(playback.fill, playback.vent, np.round(playback.estimate_lbf, 2),
                        strict=True))
    expected = [(r.fill, r.vent, round(r.estimate_lbf, 2)) for r in recorded]
    differ = [i for i, (a, b) in enumerate(zip(replayed, expected, strict=True)) if a != b]
    assert not differ, f"{len(differ)} answers differ, the first at frame {differ[0]}"


@pytest.mark.stub
def test_the_log_is_what_make_logs_makes():
    spec = importlib.util.spec_from_file_location("make_logs", LOGS / "make_logs.py")
    make_logs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make_logs)
    assert make_logs.main(["--check"]) == 0
