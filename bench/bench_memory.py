"""Memory of fast runs: MB held per simulated hour, and growth over many runs in one process.

Two measurements, each in a fresh child process so that neither sees the other's heap:

- ``per-hour``: fast runs of the ``long-mission`` scenario (10 Hz, KF stub on the virtual bus,
  no files) of 5 s and of ``--hours``, each with ``tracemalloc`` on: the peak traced while the
  run ran and what is still traced while its result is held. Per simulated hour is the
  difference between the two over the difference in simulated time (what a run costs whatever
  its length, imports and caches aside, is not per hour); also the record's own arrays, and
  RSS before and after the long run.
- ``runs``: ``--runs`` fast runs of ``paper-step`` one after the other in one process, RSS after
  each (``/proc/self/statm``), after a first 10 runs of warm-up (imports, caches, the allocator's
  arenas): growth = last RSS - RSS after warm-up.

Usage: ``.venv/bin/python bench/bench_memory.py [--runs 200] [--hours 1] [--only per-hour|runs]``
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

MB = 1024 * 1024


def rss_mb() -> float:
    """This process's resident set, MB."""
    with open("/proc/self/statm") as handle:
        pages = int(handle.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / MB


def record_mb(record) -> float:
    """The bytes of every array the record holds, MB."""
    total = 0
    for value in vars(record).values():
        nbytes = getattr(value, "nbytes", None)
        if nbytes is not None:
            total += nbytes
    return total / MB


def _traced_run(duration_s: float):
    from hil.runner.run import RunOptions, run_bench

    gc.collect()
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    t0 = time.perf_counter()
    result = run_bench(RunOptions(scenario="long-mission", duration_s=duration_s, seed=5))
    wall = time.perf_counter() - t0
    gc.collect()
    held, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return result, wall, (held - base) / MB, (peak - base) / MB


def per_hour(hours: float) -> dict:
    from hil.runner.run import RunOptions, run_bench

    run_bench(RunOptions(scenario="paper-step", duration_s=5.0))  # imports, caches
    short, _, short_held, short_peak = _traced_run(5.0)
    del short
    gc.collect()
    rss0 = rss_mb()
    result, wall, held, peak = _traced_run(3600.0 * hours)
    extra_h = (result.loop.record.duration_s - 5.0) / 3600.0
    return {
        "simulated_h": result.loop.record.duration_s / 3600.0,
        "samples": result.loop.record.samples,
        "wall_s": wall,
        "record_mb_per_h": record_mb(result.loop.record) * 3600.0
        / result.loop.record.duration_s,
        "held_mb_per_h": (held - short_held) / extra_h,
        "peak_mb_per_h": (peak - short_peak) / extra_h,
        "short_held_mb": short_held,
        "short_peak_mb": short_peak,
        "rss_growth_mb": rss_mb() - rss0,
        "verdict": result.verdict.value,
    }


def runs(n: int, warmup: int = 10) -> dict:
    from hil.runner.run import RunOptions, run_bench

    options = RunOptions(scenario="paper-step")
    for _ in range(warmup):
        run_bench(options)
    gc.collect()
    start = rss_mb()
    samples = []
    t0 = time.perf_counter()
    for _ in range(n):
        result = run_bench(options)
        samples.append(rss_mb())
    gc.collect()
    end = rss_mb()
    return {
        "runs": n,
        "wall_s": time.perf_counter() - t0,
        "rss_after_warmup_mb": start,
        "rss_end_mb": end,
        "growth_mb": end - start,
        "rss_max_mb": max(samples),
        "growth_first_half_mb": samples[n // 2 - 1] - start if n >= 2 else 0.0,
        "growth_second_half_mb": end - samples[n // 2 - 1] if n >= 2 else 0.0,
        "last_verdict": result.verdict.value,
    }


def _child(what: str, args: argparse.Namespace) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--child", what, "--runs", str(args.runs),
         "--hours", str(args.hours)],
        check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--hours", type=float, default=1.0)
    parser.add_argument("--only", choices=("per-hour", "runs"))
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        figures = per_hour(args.hours) if args.child == "per-hour" else runs(args.runs)
        print(json.dumps(figures))
        return 0
    from machine import describe

    print(describe())
    if args.only in (None, "per-hour"):
        f = _child("per-hour", args)
        print(f"per simulated hour (long-mission, 10 Hz, {f['samples']} samples, "
              f"{f['wall_s']:.1f} s wall): record {f['record_mb_per_h']:.2f} MB/h, "
              f"held {f['held_mb_per_h']:.2f} MB/h, peak {f['peak_mb_per_h']:.2f} MB/h "
              f"(tracemalloc; a 5 s run: held {f['short_held_mb']:.2f} MB, peak "
              f"{f['short_peak_mb']:.2f} MB); RSS +{f['rss_growth_mb']:.1f} MB during the long "
              f"run; verdict {f['verdict']}")
    if args.only in (None, "runs"):
        f = _child("runs", args)
        print(f"{f['runs']} paper-step runs in one process ({f['wall_s']:.1f} s): RSS "
              f"{f['rss_after_warmup_mb']:.1f} → {f['rss_end_mb']:.1f} MB, growth "
              f"{f['growth_mb']:+.2f} MB (first half {f['growth_first_half_mb']:+.2f}, second "
              f"half {f['growth_second_half_mb']:+.2f}); max {f['rss_max_mb']:.1f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
