"""``hil_link`` and ``hil_bus``: the controller on the bus, paced by the session's clock."""

from __future__ import annotations

import pytest
from conftest import run

from hil.paths import fixtures_dir
from tests.protocol.mappings import counterless_mapping

FIXTURES = fixtures_dir()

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


ALT_PLAY = """
from hil.protocol import LoadCell, Setpoint, SetpointMode


def test_play(hil_link):
    with hil_link("ma", deadband_lbf=5.0) as link:
        frames = []
        for k in range(40):  # past the 4-bit counter's wrap, twice
            for frame in ([Setpoint(30.0, 5.0, SetpointMode.REGULATE, k & 0xF)] if k % 10 == 0
                          else []) + [LoadCell(40.0, k & 0xF)]:
                msg = link.codec.encode(frame)
                msg.timestamp = k / 10
                frames.append(msg)
        playback = link.play(frames, reply_timeout_s=2.0)
    assert playback.frames == 40
    assert list(playback.counter) == [k & 0xF for k in range(40)]
    assert playback.missed == 0 and playback.unmatched_replies == 0, playback
    assert playback.fill.all() and not playback.vent.any()  # 40 lbf is above 30 +- 5: fill
"""


def test_playback_reads_the_counter_where_the_users_dbc_puts_it(pytester):
    # fixtures/vbs-alt.dbc: a Motorola 4-bit counter in byte 3's high nibble, beside flag bits;
    # a fixed byte read as the counter would await echoes that never come, and miss them all.
    pytester.makepyfile(test_alt=ALT_PLAY)
    run(pytester, f"--hil-dbc={FIXTURES / 'vbs-alt.dbc'}",
        f"--hil-mapping={FIXTURES / 'vbs-alt.toml'}").assert_outcomes(passed=1)


def test_playback_pairs_replies_by_arrival_when_the_loadcell_has_no_counter(pytester):
    mapping = counterless_mapping(pytester.path)
    pytester.makepyfile(test_alt=ALT_PLAY.replace(
        "assert list(playback.counter) == [k & 0xF for k in range(40)]",
        "assert (playback.counter == -1).all()"))
    run(pytester, f"--hil-mapping={mapping}").assert_outcomes(passed=1)
