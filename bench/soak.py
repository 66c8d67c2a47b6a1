"""Soak: one long real-time run at 10 Hz, RSS sampled every minute (``make soak``).

The ``long-mission`` scenario in real time against the KF stub (on a thread, the in-process
virtual bus, unless ``--bus`` names another), writing its files as a user's run does
(trace.csv, bus.blf, report.json into a temporary folder, removed afterwards unless ``--out``).
A thread samples this process's RSS every ``--every`` seconds. Passes (exit 0) when RSS grew by
at most ``--max-growth-mb`` from the first sample to the last, no reply was missed, and the run's
own verdict is ``pass``: a soak whose run failed or could not judge its checks is no soak that
held (:func:`soak_failures`).

Usage: ``.venv/bin/python bench/soak.py [--duration 3600] [--every 60]``; ``make soak
SOAK_S=300`` for five minutes. Not part of ``make bench`` (it takes its duration in real time).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_memory import rss_mb  # noqa: E402
from machine import describe  # noqa: E402


def soak_failures(verdict: str, failed: list[str], growth_mb: float, max_growth_mb: float,
                  missed: float, late: float) -> list[str]:
    """Why a soak did not pass, one reason each (empty: it passed)."""
    reasons = []
    if verdict != "pass":
        reasons.append(f"verdict {verdict}" + (f" ({', '.join(failed)} failed)" if failed
                                               else ""))
    if not growth_mb <= max_growth_mb:
        reasons.append(f"RSS grew {growth_mb:+.2f} MB (limit {max_growth_mb:g})")
    if missed != 0 or late != 0:
        reasons.append(f"{missed:g} missed replies (+{late:g} while the bench was late)")
    return reasons


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=3600.0, help="seconds of real time")
    parser.add_argument("--every", type=float, default=60.0, help="RSS sample interval, s")
    parser.add_argument("--max-growth-mb", type=float, default=5.0)
    parser.add_argument("--bus", default=None, help="a bus spec (default: virtual, stub thread)")
    parser.add_argument("--out", type=Path, default=None, help="keep the run's files here")
    args = parser.parse_args()

    from hil.runner.run import RunOptions, run_bench

    out = args.out or Path(tempfile.mkdtemp(prefix="vbs-hil-soak-"))
    samples: list[tuple[float, float]] = []
    done = threading.Event()
    t0 = time.monotonic()

    def sample() -> None:
        while True:
            samples.append((time.monotonic() - t0, rss_mb()))
            if done.wait(args.every):
                return

    sampler = threading.Thread(target=sample, name="soak-rss", daemon=True)
    print(describe())
    print(f"soak: long-mission, {args.duration:g} s real time at 10 Hz, RSS every "
          f"{args.every:g} s, files in {out}", flush=True)
    sampler.start()
    try:
        result = run_bench(RunOptions(scenario="long-mission", controller="kf", fast=False,
                                      bus=args.bus, duration_s=args.duration, out_dir=out))
    finally:
        done.set()
        sampler.join()
        samples.append((time.monotonic() - t0, rss_mb()))
        if args.out is None:
            shutil.rmtree(out, ignore_errors=True)
    for t, rss in samples:
        print(f"  {t:8.1f} s  RSS {rss:7.2f} MB")
    first, last = samples[0][1], samples[-1][1]
    # From the first minute on: the start (imports, the stub, the first chunk) is not growth.
    base = samples[1][1] if len(samples) > 2 else first
    growth = last - base
    missed = result.check("timing.missed_replies").value
    late = result.check("timing.missed_while_bench_late").value
    sched = result.check("timing.bench_schedule_error_p99_us").value
    failures = soak_failures(result.verdict.value, [m.name for m in result.failures()], growth,
                             args.max_growth_mb, missed, late)
    after_s = samples[1][0] if len(samples) > 2 else 0.0
    print(f"RSS {first:.2f} MB at start, {base:.2f} MB after {after_s:.0f} s, {last:.2f} MB "
          f"at the end: growth {growth:+.2f} MB (limit {args.max_growth_mb:g}); "
          f"missed replies {missed:g} (+{late:g} while the bench was late); bench lateness p99 "
          f"{sched:.1f} us; samples {result.loop.record.samples}; verdict "
          f"{result.verdict.value}; pid {os.getpid()}")
    print("soak:", "FAIL: " + "; ".join(failures) if failures else "PASS")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
