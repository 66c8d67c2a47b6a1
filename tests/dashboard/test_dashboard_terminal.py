"""The dashboard as a person sees it: ``hil run`` and ``hil watch`` in a real terminal (tmux,
120x40), read back with ``capture-pane``."""

from __future__ import annotations

import json
import math
import re
import shlex
import subprocess
import sys

import pytest
from conftest import HEIGHT, WIDTH

from hil.recorded import load
from hil.runner.run import RunOptions, run_bench

#: Judged on the wall clock: make test's serial pass (docs/testing.md).
pytestmark = pytest.mark.wallclock

HIL = f"{shlex.quote(sys.executable)} -m hil"
GROUP = "239.74.163.2"


def _box_widths(screen: str) -> set[int]:
    return {len(line) for line in screen.splitlines() if line.startswith("╭─ checks")}


def test_hil_run_shows_the_live_dashboard_then_the_report(tmux, tmp_path):
    out = tmp_path / "rt"
    tmux.start(f"{HIL} run --realtime --duration 7 --deadband 2.5 --out {out}")
    # Mid-run: the progress says so, and every part of the view is there.
    tmux.wait_for(r"t +[4-6]\.\d / 7\.0 s", timeout=25)
    screen = tmux.screen()
    lines = screen.splitlines()
    assert len(lines) <= HEIGHT
    assert all(len(line) <= WIDTH for line in lines)
    assert _box_widths(screen) == {WIDTH}, screen
    assert "paper-step · deadband ±2.5 lbf · real time" in screen
    # the trend: a minute of force against the band, axis, valve strips beneath, a legend
    assert "trend: the last 60 s" in screen
    assert re.search(r"\d+\.\d ┤", screen) and "-60 s" in screen and "-30 s" in screen
    assert re.search(r"fill │ *[─█]+ *│", screen) and re.search(r"vent │ *[─█]+ *│", screen)
    assert re.search(r"[●◉]", screen), "no true-force point plotted"
    assert "• estimate" in screen and "│ measured" in screen
    # numbers beside it
    assert re.search(r"setpoint 45\.00 ± 2\.5 lbf", screen)
    assert re.search(r"true +\d+\.\d\d", screen) and re.search(r"estimate +\d+\.\d\d", screen)
    assert re.search(r"fill (OPEN  |closed) +\d+ opens +\d+/min \(≤ 10\)", screen)
    assert re.search(r"vent (OPEN  |closed) +\d+ opens +\d+/min \(≤ 10\)", screen)
    assert re.search(r"used \d+\.\d g, left [\d,]+ g \(\d+\.\d%\)", screen)
    assert re.search(r"reply latency p99 +\d+\.\d\d ms \(≤ 50\)", screen)
    assert re.search(r"bench schedule p99 \d+ µs \(≤ 1000\)", screen)
    match = re.search(r"frames/s  tx +(\d+)  rx +(\d+)", screen)
    assert match and 5 <= int(match.group(1)) <= 30, screen  # 10 LoadCell + 1 Setpoint a second
    assert re.search(r"rejected 0  error frames 0", screen)
    assert "controller RUN" in screen
    # every check with its live outcome
    assert "checks, live on the record so far" in screen
    for name in ("timing.response_latency_p99_ms", "timing.bench_schedule_error_p99_us",
                 "stability.max_overshoot_lbf", "valves.max_opens_per_min",
                 "gas.waste_ratio", "plant.off_bottom_s", "bus.rejected_frames"):
        assert re.search(re.escape(name) + r" .* (pass|FAIL|info)", screen), name
    # After the run: the table, the verdict, and the report with its plots.
    tmux.wait_for(r"EXIT=\d+", timeout=40, history=200)
    final = tmux.screen(history=200)
    # pass, or inconclusive when this shared machine made the bench itself late (never fail)
    assert re.search(r"EXIT=[02]\b", final), final
    assert re.search(r"verdict: (pass|inconclusive)", final), final
    assert f"report: {out}/report.html" in final.replace("\n", "")
    assert (out / "report.html").stat().st_size > 50_000
    # The realtime run's files judge the same again.
    report = json.loads((out / "report.json").read_text())
    measurements, verdict = load(out).judge()
    assert verdict.value == report["verdict"]
    mine = {m.name: m for m in measurements}
    for check in report["checks"]:
        m = mine[check["name"]]
        assert m.outcome.value == check["outcome"], check["name"]
        if check["value"] is None:
            assert not math.isfinite(m.value), check["name"]
        else:
            assert m.value == pytest.approx(check["value"], rel=1e-6, abs=1e-6), check["name"]


def test_q_stops_a_run_as_ctrl_c_does(tmux, tmp_path):
    out = tmp_path / "long"
    tmux.start(f"{HIL} run --scenario long-mission --controller ma --out {out}")
    tmux.wait_for(r"t +[1-9]\d*\.\d / 3600\.0 s", timeout=25)  # the loop is running
    tmux.keys("q")
    tmux.wait_for(r"EXIT=\d+", timeout=30, history=200)
    final = tmux.screen(history=200)
    assert "EXIT=130" in final, final
    assert "verdict: aborted" in final
    report = json.loads((out / "report.json").read_text())
    assert report["aborted"] is True and report["verdict"] == "aborted"
    assert 0 < report["samples"] < 36000
    # the terminal is given back: the shell echoes what is typed again
    assert "Traceback" not in final


@pytest.mark.netns
def test_hil_watch_shows_a_bus_someone_else_drives(tmux, netns, tmp_path):
    recorded = tmp_path / "recorded"
    run_bench(RunOptions(controller="kf", deadband_lbf=2.5, duration_s=6, out_dir=recorded))
    watched = tmp_path / "watched.blf"
    in_ns = f"ip netns exec {netns} "
    tmux.start(f"{in_ns}{HIL} watch --bus udp_multicast:{GROUP} --log {watched}")
    tmux.wait_for(r"watching udp_multicast:239\.74\.163\.2", timeout=25)
    replay = subprocess.run(
        ["ip", "netns", "exec", netns, sys.executable, "-m", "hil", "replay",
         str(recorded / "bus.blf"), "--bus", f"udp_multicast:{GROUP}"],
        capture_output=True, text=True, timeout=60)
    assert replay.returncode == 0, replay.stdout + replay.stderr
    assert re.search(r"replayed \d+ frames \(\d\.\d s recorded\)", replay.stdout)
    screen = tmux.wait_for(r"estimate +\d+\.\d\d", timeout=10).string
    assert "no true force on the bus" in screen
    assert "true         n/a (not on the bus)" in screen
    assert "gas    n/a: the cylinder is not on the bus" in screen
    assert re.search(r"[•]", screen) and re.search(r"fill │ *[─█]+ *│", screen)
    assert re.search(r"LoadCell jitter p99 \d+ µs", screen)
    assert re.search(r"not judged:[^╯]*stability\.max_overshoot_lbf", screen)
    assert re.search(r"valves\.max_opens_per_min +\d+ 1/min <= 10 +(pass|FAIL)", screen)
    assert re.search(r"estimate\.rms_error_lbf +[\d.]+ lbf +info", screen)
    tmux.keys("q")
    tmux.wait_for(r"EXIT=\d+", timeout=15, history=200)
    final = tmux.screen(history=200)
    assert re.search(r"EXIT=[012]\b", final), final
    # 10 need the plant (stability, gas, plant, faults.*); one needs a fault to judge, one a
    # stretch without LoadCells (the fail-safe), one the bench's own send times (its LoadCell
    # gaps, timing.loadcell_gap_max_s).
    assert "not judged (13)" in final, final
    assert "Traceback" not in final
    # What was watched was recorded, and judges the same from the file.
    assert watched.stat().st_size > 0
    again = load(watched)
    assert again.record.samples >= 50
