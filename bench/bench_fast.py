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

``--profile`` instead: where a fast paper run's CPU goes, by part of the bench (below).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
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


def _run(link: str, files: bool, tmp: Path, what: str,
         cpu: list[float]) -> Callable[[int], float]:
    """One paper run in this process: its wall time (``whole`` run_bench or the ``loop``);
    the whole call's CPU seconds (every thread's) are appended to ``cpu``."""
    def once(i: int) -> float:
        out = tmp / f"{link}-{i}" if files else None
        start, start_cpu = time.perf_counter(), time.process_time()
        result = run_bench(RunOptions(controller="kf", deadband_lbf=1.25, seed=i, link=link,
                                      out_dir=out))
        whole = time.perf_counter() - start
        if i:
            cpu.append(time.process_time() - start_cpu)
        return whole if what == "whole" else result.loop.wall_s
    return once


def simulated(rounds: int) -> None:
    with tempfile.TemporaryDirectory() as folder:
        tmp = Path(folder)
        for what, files, label in (("whole", True, "whole run_bench, files written"),
                                   ("whole", False, "whole run_bench, no files"),
                                   ("loop", True, "loop alone (ClosedLoop.run)")):
            cpu_lock: list[float] = []
            cpu_thread: list[float] = []
            lock, thread, ratio = _pairs(rounds, _run("lockstep", files, tmp, what, cpu_lock),
                                         _run("thread", files, tmp, what, cpu_thread))
            print(f"| paper 315 s KF ±1.25, {label}: wall | {lock * 1e3:.0f} ms "
                  f"({PAPER_S / lock:,.0f}×) | {thread * 1e3:.0f} ms ({PAPER_S / thread:,.0f}×) "
                  f"| {ratio:.2f}× |")
            if what == "whole":
                a, b = statistics.median(cpu_lock), statistics.median(cpu_thread)
                print(f"| paper 315 s KF ±1.25, {label}: CPU | {a * 1e3:.0f} ms "
                      f"({PAPER_S / a:,.0f}×) | {b * 1e3:.0f} ms ({PAPER_S / b:,.0f}×) "
                      f"| {b / a:.2f}× |")


def sweep(rounds: int) -> None:
    walls = []
    run_sweep(["ma", "kf"], [7.0], 1)  # warm-up
    for _ in range(rounds):
        start = time.perf_counter()
        run_sweep(["ma", "kf"], [7.0, 5.0, 2.5, 1.25], 1)
        walls.append(time.perf_counter() - start)
    print(f"| sweep, 8 cases × 315 s, {min(len(os.sched_getaffinity(0)), 8)} workers, "
          f"lock-step | {statistics.median(walls):.2f} s (best {min(walls):.2f} s) | | |")


def _cpu_children() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _process(argv: list[str], cpu: list[float] | None = None) -> Callable[[int], float]:
    """One whole process, wall clock; its CPU seconds (user + system, its own children that it
    waits for included, a detached report drawing not) are appended to ``cpu``."""
    def once(i: int) -> float:
        with tempfile.TemporaryDirectory() as out:
            before = _cpu_children()
            start = time.perf_counter()
            subprocess.run([*argv, "--out", str(Path(out) / "run")] if argv[1] == "run"
                           else argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           check=False)
            wall = time.perf_counter() - start
            if cpu is not None and i:
                cpu.append(_cpu_children() - before)
            return wall
    return once


def processes(rounds: int, before: str | None) -> None:
    cases = [("paper 315 s", [HIL, "run", "--no-dashboard"]),
             ("10 s of paper-step", [HIL, "run", "--no-dashboard", "--duration", "10"]),
             ("(`make demo`)", [HIL, "demo"])]
    for label, argv in cases:
        if before:
            old = [before, *argv[1:]]
            against = f"`{before}`"
        elif argv[1] == "run":
            old = [*argv, "--link", "thread", "--html", "wait"]
            against = "`--link thread --html wait`"
        else:
            cpu: list[float] = []
            once = _process(argv, cpu)
            walls = [once(i) for i in range(rounds + 1)][1:]
            print(f"| `hil demo` (`make demo`), whole process: wall / CPU | "
                  f"{statistics.median(walls):.2f} s / {statistics.median(cpu):.2f} s | | |")
            continue
        cpu_a: list[float] = []
        cpu_b: list[float] = []
        a, b, ratio = _pairs(rounds, _process(argv, cpu_a), _process(old, cpu_b))
        ca, cb = statistics.median(cpu_a), statistics.median(cpu_b)
        print(f"| `hil {argv[1]}` {label}, whole process: wall / CPU | {a:.2f} s / {ca:.2f} s "
              f"| {b:.2f} s / {cb:.2f} s ({against}) | {ratio:.2f}× / {cb / ca:.2f}× |")


#: Where a sampled frame's file puts it (the first pattern that matches its path).
_PARTS = (
    ("codec (hil/protocol/codec.py)", "hil/protocol/codec.py"),
    ("codec (hil/protocol/codec.py)", "hil/protocol/straight.py"),  # its generated code
    ("CRC (hil/protocol/integrity.py)", "hil/protocol/integrity.py"),
    ("frame and row constructors (generated __init__/__new__)", "<string>"),
    ("firmware stub's logic (firmware_stub/)", "firmware_stub/"),
    ("trace CSV row (hil/runner/recorder.py)", "hil/runner/recorder.py"),
    ("bus log (python-can's BLF writer)", "can/io/"),
    ("python-can Message", "can/"),
    ("loop (hil/runner/loop.py)", "hil/runner/loop.py"),
    ("reply pairing (hil/runner/pairing.py)", "hil/runner/pairing.py"),
    ("lock-step link (hil/bus/lockstep.py)", "hil/bus/lockstep.py"),
    ("plant and load cell (hil/plant, hil/sensors, hil/faults/sensor.py)", "hil/plant/"),
    ("plant and load cell (hil/plant, hil/sensors, hil/faults/sensor.py)", "hil/sensors/"),
    ("plant and load cell (hil/plant, hil/sensors, hil/faults/sensor.py)", "hil/faults/sensor"),
    ("record and checks (hil/checks, hil/trace.py)", "hil/checks/"),
    ("record and checks (hil/checks, hil/trace.py)", "hil/trace.py"),
    ("set-up: scenario, profile, codec, report (hil/)", "hil/"),
)


def _part(path: str) -> str:
    for name, pattern in _PARTS:
        if pattern in path:
            return name
    return "other (stdlib, numpy, zlib)"


def profile(runs: int) -> None:
    """Sample this thread's innermost Python frame every 0.5 ms while ``runs`` paper runs
    (files written, lock-step) go, and print the share of samples each part of the bench
    holds. Time in C (``csv.writer``, ``zlib``) counts to the Python function that called it.
    A statistical profile without a profiler's hook on every call, which would inflate the
    many small functions of a sample."""
    main_id = threading.get_ident()
    samples: Counter = Counter()
    done = threading.Event()

    def sampler() -> None:
        while not done.wait(0.0005):
            frame = sys._current_frames().get(main_id)
            if frame is not None:
                samples[_part(frame.f_code.co_filename)] += 1

    with tempfile.TemporaryDirectory() as folder:
        run_bench(RunOptions(controller="kf", deadband_lbf=1.25, seed=0,
                             out_dir=Path(folder) / "warm-up"))
        switch = sys.getswitchinterval()
        sys.setswitchinterval(1e-4)  # the sampler gets the interpreter when it wakes
        thread = threading.Thread(target=sampler, daemon=True)
        start_cpu = time.process_time()
        thread.start()
        try:
            for i in range(1, runs + 1):
                run_bench(RunOptions(controller="kf", deadband_lbf=1.25, seed=i,
                                     out_dir=Path(folder) / str(i)))
        finally:
            done.set()
            thread.join()
            sys.setswitchinterval(switch)
        cpu = (time.process_time() - start_cpu) / runs
    total = sum(samples.values())
    print(f"{runs} paper runs (KF ±1.25, files, lock-step), {cpu * 1e3:.0f} ms CPU a run "
          f"with the sampler ({PAPER_S / cpu:,.0f}× real time); {total} samples\n")
    print("| part | share | µs a sample (of 3150) |\n|---|---|---|")
    for name, n in samples.most_common():
        print(f"| {name} | {100 * n / total:.1f} % | {cpu * n / total / 3150 * 1e6:.1f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer rounds")
    parser.add_argument("--before", metavar="HIL",
                        help="another installation's hil command to compare whole processes to")
    parser.add_argument("--profile", action="store_true",
                        help="where a fast paper run's CPU goes, by part (no comparison)")
    args = parser.parse_args()
    rounds = 3 if args.quick else 7
    print(f"machine: {describe()}; load average {os.getloadavg()[0]:.1f} at the start\n")
    if args.profile:
        profile(5 if args.quick else 20)
        return
    print("| fast runs | lock-step (now) | before | before / now |\n|---|---|---|---|")
    simulated(rounds)
    sweep(max(rounds // 2, 1))
    processes(max(rounds // 2, 2), args.before)
    print(f"\nload average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
