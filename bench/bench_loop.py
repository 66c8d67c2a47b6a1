"""The closed loop's speed and timing, measured side by side in one run.

    .venv/bin/python bench/bench_loop.py [--quick]

1. Simulated time: the paper's 315 s run through the in-process virtual bus (KF stub on a thread,
   ``--link thread``, files written), best and median of several runs, as a multiple of real
   time (target ≥ 1000×). The lock-step link, a fast run's default, is ``bench_fast.py``'s, and
   so is the 8-case sweep (it runs on that link).
2. Real time at 100 Hz and 1 kHz load-cell rates: the bench's own LoadCell schedule error
   (send time against its absolute deadline) and, on the same bus in the same run, python-can's
   ``send_periodic`` at the same period; both streams' interval error is taken from the frames'
   bus timestamps at a third node, so the ratio compares like with like (target ≤ 50 µs p99).
3. Reaction: from a ValveCmd received to the plant running with it (target p99 ≤ 200 µs).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import can
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from machine import describe  # noqa: E402

from hil.runner.run import RunOptions, run_bench  # noqa: E402


def simulated(repeats: int, *, files: bool = True, one_core: bool = True) -> None:
    """The whole ``run_bench`` call, timed from start to end (stub start-up, judging and the
    files included). ``one_core=False`` lets the bench and stub threads use both cores, as
    before ``hil.runner.realtime.one_core``: the side-by-side that explains why it is there."""
    import contextlib

    import hil.runner.run as run_module

    walls = []
    saved = run_module.one_core
    if not one_core:
        run_module.one_core = contextlib.nullcontext
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for i in range(repeats):
                start = time.perf_counter()
                run_bench(RunOptions(controller="kf", deadband_lbf=1.25, seed=i, link="thread",
                                     out_dir=Path(tmp) / str(i) if files else None))
                walls.append(time.perf_counter() - start)
    finally:
        run_module.one_core = saved
    best, median = min(walls), statistics.median(walls)
    what = ("files written" if files else "no files") + ("" if one_core else ", threads free")
    print(f"| paper-step 315 s, KF ±1.25, virtual bus, {what} | median {median:.3f} s "
          f"({315 / median:,.0f}×) | best {best:.3f} s ({315 / best:,.0f}×) |")


def _profile_at(rate_hz: float, folder: Path) -> Path:
    path = folder / f"paper-{rate_hz:g}hz.toml"
    text = (f'name = "paper-{rate_hz:g}hz"\n[loadcell]\nsample_rate_hz = {rate_hz}\n'
            "lowpass_cutoff_hz = 0.0\n")
    path.write_text(text)
    return path


def realtime(rate_hz: float, duration_s: float) -> None:
    period = 1.0 / rate_hz
    channel = f"bench-rt-{rate_hz:g}"
    with tempfile.TemporaryDirectory() as tmp:
        profile = _profile_at(rate_hz, Path(tmp))
        observer = can.Bus(interface="virtual", channel=channel)
        periodic_bus = can.Bus(interface="virtual", channel=channel)
        stamps: dict[int, list[float]] = {0x100: [], 0x7F0: []}
        done = threading.Event()

        def watch() -> None:
            while not done.is_set():
                msg = observer.recv(timeout=0.05)
                if msg is not None and msg.arbitration_id in stamps:
                    stamps[msg.arbitration_id].append(msg.timestamp)

        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
        task = periodic_bus.send_periodic(
            can.Message(arbitration_id=0x7F0, data=bytes(8), is_extended_id=False), period)
        try:
            result = run_bench(RunOptions(controller="kf", deadband_lbf=2.5, fast=False,
                                          bus=f"virtual:{channel}", plant=str(profile),
                                          duration_s=duration_s))
        finally:
            task.stop()
            done.set()
            watcher.join()
            observer.shutdown()
            periodic_bus.shutdown()
    own = np.abs(result.loop.record.schedule_error_s) * 1e6
    intervals = {}
    for frame_id, ts in stamps.items():
        error = np.abs(np.diff(np.asarray(ts)) - period) * 1e6
        intervals[frame_id] = error[10:]  # skip the start-up
    bench_p99 = np.percentile(intervals[0x100], 99)
    periodic_p99 = np.percentile(intervals[0x7F0], 99)
    reaction_us = [result.loop.reaction_s.percentile(q) * 1e6 for q in (50, 99)]
    missed = int(np.isnan(result.loop.record.latency_s).sum())
    print(f"| {rate_hz:g} Hz, {duration_s:g} s | bench lateness p50 {np.median(own):.1f} / "
          f"p99 {np.percentile(own, 99):.1f} / max {own.max():.0f} µs | bench interval error "
          f"p99 {bench_p99:.1f} µs | send_periodic interval error p99 {periodic_p99:.1f} µs | "
          f"ratio {periodic_p99 / bench_p99:.1f}× | reaction p50 {reaction_us[0]:.0f} / "
          f"p99 {reaction_us[1]:.0f} µs | missed {missed} "
          f"| {'; '.join(result.report['scheduling'])} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer repeats, shorter runs")
    args = parser.parse_args()
    print(f"machine: {describe()}\n")
    print("| simulated time | | |\n|---|---|---|")
    simulated(3 if args.quick else 7)
    simulated(3 if args.quick else 7, files=False)
    simulated(3 if args.quick else 7, files=False, one_core=False)
    print("\n| real time | bench's own | bench stream | send_periodic | ratio | reaction | "
          "missed | scheduling |\n|---|---|---|---|---|---|---|---|")
    for rate in (100.0, 1000.0):
        realtime(rate, 5.0 if args.quick else 20.0)


if __name__ == "__main__":
    main()
