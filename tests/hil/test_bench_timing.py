"""Timing that only a real clock or a real adapter can show: skipped (with the reason) where the
bench lacks the feature, and run by ``--hil-realtime`` or on an adapter named by ``--hil-bus``.
"""

from __future__ import annotations

import numpy as np
import pytest
from paper_signals import SAMPLE_PERIOD_S, bench_frames

#: Judged on the wall clock: make test's serial pass (docs/testing.md).
pytestmark = pytest.mark.wallclock


@pytest.mark.realtime
def test_the_controller_answers_within_the_frame_budget_in_real_time(hil_run):
    result = hil_run("paper-step", controller="kf", deadband_lbf=5.0, duration_s=30.0)
    assert result.verdict.value != "inconclusive", result.summary()  # the bench kept time
    assert result.check("timing.response_latency_p99_ms", at_most=20.0)
    assert result.check("timing.missed_replies")
    assert result.check("timing.heartbeat_period_max_s")


@pytest.mark.hardware
def test_every_frame_is_answered_over_the_adapter(hil_link, hil_measure):
    t = np.round(np.arange(0.0, 20.0, SAMPLE_PERIOD_S), 6)
    force = np.full(t.size, 30.0)
    with hil_link("kf", deadband_lbf=5.0) as link:
        playback = link.play(bench_frames(link.codec, t, force, np.full(t.size, 30.0), 5.0))
    assert hil_measure("playback.missed_replies", playback.missed, "count", at_most=0)
    latency_ms = float(np.nanpercentile(playback.latency_s, 99) * 1e3)
    assert hil_measure("playback.latency_p99_ms", latency_ms, "ms", at_most=50.0,
                       detail=f"over {link.spec}")
