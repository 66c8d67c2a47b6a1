"""``hil_link`` and ``hil_bus``: the controller on the bus, paced by the session's clock."""

from __future__ import annotations

import pytest
from conftest import run

pytest_plugins = ["pytester"]

PLAY = """
import time

from hil.protocol import LoadCell, Setpoint, SetpointMode


def frames(codec, seconds):
    out = []
    for k in range(round(seconds * 10)):
        for frame in ([Setpoint(30.0, 5.0, SetpointMode.REGULATE, k)] if k % 10 == 0 else []) + [
                LoadCell(40.0, k & 0xFF)]:
            msg = codec.encode(frame)
            msg.timestamp = 100.0 + k / 10  # a log's clock: the first frame is t = 0
            out.append(msg)
    return out


def test_play(hil_link, hil_options):
    with hil_link("ma", deadband_lbf=5.0) as link:  # acts on its first sample, as the kf does not
        start = time.perf_counter()
        playback = link.play(frames(link.codec, 1.5))
        wall = time.perf_counter() - start
    assert playback.frames == 15 and playback.missed == 0
    assert playback.t_s[0] == 0.0 and abs(playback.t_s[-1] - 1.4) < 1e-9
    assert playback.fill[0] and not playback.vent.any()  # 40 lbf is above 30 ± 5: fill
    print(f"WALL {wall:.2f} {hil_options.clock}")
"""


@pytest.mark.wallclock
def test_fast_playback_is_lock_step_and_realtime_follows_the_timestamps(pytester):
    pytester.makepyfile(test_play=PLAY)
    fast = run(pytester, "-s")
    fast.assert_outcomes(passed=1)
    realtime = run(pytester, "-s", "--hil-realtime")
    realtime.assert_outcomes(passed=1)
    wall = {}
    for result in (fast, realtime):
        line = next(line for line in result.stdout.lines if "WALL" in line)
        seconds, clock = line.split("WALL ", 1)[1].split()
        wall[clock] = float(seconds)
    # 15 LoadCells 0.1 s apart span 1.4 s. Paced by their timestamps, a play cannot be quicker
    # than that, whatever the load; lock-step waits only for the answers (~0.03 s on a quiet
    # machine, 40x less). No upper bound on the paced play but a gross one: load only adds.
    assert wall["fast"] < 1.3 <= wall["realtime"] < 10 * 1.4


def test_each_test_gets_a_virtual_channel_of_its_own(pytester):
    pytester.makepyfile("""
        import pytest

        CHANNELS = set()

        @pytest.mark.parametrize("n", range(3))
        def test_bus(hil_bus, n):
            CHANNELS.add(hil_bus.channel_info)
            assert len(CHANNELS) == n + 1
    """)
    run(pytester).assert_outcomes(passed=3)
