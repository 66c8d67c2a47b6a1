"""Fast (simulated-time) runs, measured side by side in one process run (issue 12).

    .venv/bin/python bench/bench_fast.py [--quick] [--before PATH/TO/hil]

Each figure is a pair measured in alternation (A B A B ...), so that a shared machine's drift
hits both alike; the median of each and the median of the pairwise ratios are printed.

1. The paper's 315 s run (KF ±1.25, seed per round), the whole ``run_bench`` with files and the
   loop alone: the stub in lock-step (``--link lockstep``, the default) against the stub on a
   thread over python-can's virtual bus (``--link thread``, before). Targets: whole run
   ≥ 3,000× real time, loop ≥ 5,000×.
2. The 8-case sweep (MA and KF × 7, 5, 2.5, 1.25 lbf) across both cores: target ≤ 1 s.
3. Whole ``hil run`` processes: the paper run (report.html drawn in the background: target
   ≤ 0.5 s), a 10 s scenario (target ≤ 0.3 s), against the same run on a thread with the report
   drawn before exiting (``--link thread --html wait``, this code's old way) and, with
   ``--before``, another installation's ``hil``.
4. ``hil demo`` (what ``make demo`` runs): target ≤ 2 s.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from machine import describe  # noqa: E402

from hil.runner.run import RunOptions, run_bench  # noqa: E402
from hil.runner.sweep import run_sweep  # noqa: E402

PAPER_S = 315.0
HIL = str(Path(sys.executable).with_name("hil"))


def _pairs(rounds: int, a: Callable[[int], float], b: Callable[[int], float]):
    """``rounds`` of (a, b) in alternation; the medians and the median ratio b / a."""
    a(0), b(0)  # warm-up: imports, caches, the page cache
    got_a, got_b = [], []
    for i in range(1, rounds + 1):
        got_a.append(a(i))
        got_b.append(b(i))
    ratio = statistics.median(y / x for x, y in zip(got_a, got_b, strict=True))
    return statistics.median(got_a), statistics.median(got_b), ratio


def _run(link: str, files: bool, tmp: Path, what: str) -> Callable[[int], float]:
    def once(i: int) -> float:
        out = tmp / f"{link}-{i}" if files else None
        start = time.perf_counter()
        result = run_bench(RunOptions(controller="kf", deadband_lbf=1.25, seed=i, link=link,
                                      out_dir=out))
        whole = time.perf_counter() - start
        return whole if what == "whole" else result.loop.wall_s
    return once


def simulated(rounds: int) -> None:
    with tempfile.TemporaryDirectory() as folder:
        tmp = Path(folder)
        for what, files, label in (("whole", True, "whole run_bench, files written"),
                                   ("whole", False, "whole run_bench, no files"),
                                   ("loop", True, "loop alone (ClosedLoop.run)")):
            lock, thread, ratio = _pairs(rounds, _run("lockstep", files, tmp, what),
                                         _run("thread", files, tmp, what))
            print(f"| paper 315 s KF ±1.25, {label} | {lock * 1e3:.0f} ms "
                  f"({PAPER_S / lock:,.0f}×) | {thread * 1e3:.0f} ms ({PAPER_S / thread:,.0f}×) "
                  f"| {ratio:.2f}× |")


def sweep(rounds: int) -> None:
    walls = []
    run_sweep(["ma", "kf"], [7.0], 1)  # warm-up
    for _ in range(rounds):
        start = time.perf_counter()
        run_sweep(["ma", "kf"], [7.0, 5.0, 2.5, 1.25], 1)
        walls.append(time.perf_counter() - start)
    print(f"| sweep, 8 cases × 315 s, {min(len(os.sched_getaffinity(0)), 8)} workers, "
          f"lock-step | {statistics.median(walls):.2f} s (best {min(walls):.2f} s) | | |")


def _process(argv: list[str]) -> Callable[[int], float]:
    def once(i: int) -> float:
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            subprocess.run([*argv, "--out", str(Path(out) / "run")] if argv[1] == "run"
                           else argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           check=False)
            return time.perf_counter() - start
    return once


def processes(rounds: int, before: str | None) -> None:
    run = [HIL, "run", "--no-dashboard"]
    for label, extra in (("paper 315 s", []), ("10 s of paper-step", ["--duration", "10"])):
        after = _process([*run, *extra])
        old = ([before, "run", "--no-dashboard", *extra] if before
               else [*run, *extra, "--link", "thread", "--html", "wait"])
        a, b, ratio = _pairs(rounds, after, _process(old))
        against = f"`{before} run`" if before else "`--link thread --html wait`"
        print(f"| `hil run` {label}, whole process | {a:.2f} s | {b:.2f} s ({against}) "
              f"| {ratio:.2f}× |")
    demo = _process([HIL, "demo"])
    if before:
        a, b, ratio = _pairs(rounds, demo, _process([before, "demo"]))
        print(f"| `hil demo` (`make demo`), whole process | {a:.2f} s | {b:.2f} s "
              f"(`{before} demo`) | {ratio:.2f}× |")
    else:
        demo(0)
        walls = [demo(i) for i in range(rounds)]
        print(f"| `hil demo` (`make demo`), whole process | {statistics.median(walls):.2f} s "
              "| | |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer rounds")
    parser.add_argument("--before", metavar="HIL",
                        help="another installation's hil command to compare whole processes to")
    args = parser.parse_args()
    rounds = 3 if args.quick else 7
    print(f"machine: {describe()}; load average {os.getloadavg()[0]:.1f} at the start\n")
    print("| fast runs | lock-step (now) | before | before / now |\n|---|---|---|---|")
    simulated(rounds)
    sweep(max(rounds // 2, 1))
    processes(max(rounds // 2, 2), args.before)
    print(f"\nload average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
