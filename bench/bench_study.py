"""Monte-Carlo studies: throughput per core, each backend's cost per case, 1 → 2 worker scaling.

    .venv/bin/python bench/bench_study.py [--cases N] [--quick]

1. The paper run (paper-step, 315 s, MA and KF alternately at ±2.5 lbf, nominal plant) in
   this process, one case after the other: cases per second on one core.
2. Each backend's overhead per case: the same batch of 1 s cases (10 samples: almost nothing
   but the case's set-up and its trip through the backend) in this process, on one local worker
   process and on a one-worker Dask LocalCluster, warm (workers started and used once). The
   difference per case is what the backend adds; start-up is given apart.
3. Scaling: N paper-run cases (default 200; the issue's figure is ``--cases 1000``) on 1 and
   on 2 local workers, side by side in this run: speed-up and efficiency.
4. An estimate for a 64-core Dask cluster from 1-3: 64 × the measured 2-worker efficiency over
   (the per-core time per case + Dask's overhead per case).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from machine import describe  # noqa: E402

from hil.study.backends import DaskBackend, InProcessBackend, LocalBackend  # noqa: E402
from hil.study.engine import make_cases, run_cases  # noqa: E402
from hil.study.seeds import draws  # noqa: E402
from hil.study.uncertainty import Uncertainty  # noqa: E402


def paper_cases(n: int, *, duration_s: float | None = None):
    """``n`` nominal paper-step cases, MA and KF alternately at ±2.5 lbf."""
    half = (n + 1) // 2
    cases = make_cases(scenario="paper-step", controllers=["ma", "kf"], deadbands_lbf=[2.5],
                       draws=draws(Uncertainty(), 2026, range(half)), duration_s=duration_s)
    # Interleave so that any prefix holds both controllers.
    return [c for pair in zip(cases[:half], cases[half:], strict=True) for c in pair][:n]


def timed(cases, backend) -> float:
    start = time.perf_counter()
    results = run_cases(cases, backend=backend)
    assert len(results) == len(cases)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cases", type=int, default=200,
                        help="paper-run cases for the 1 → 2 worker scaling (default 200)")
    parser.add_argument("--quick", action="store_true", help="fewer cases everywhere")
    args = parser.parse_args()
    n_scale = 20 if args.quick else args.cases
    n_rate = 4 if args.quick else 10
    n_tiny = 20 if args.quick else 100
    print(f"machine: {describe()}")
    print(f"command: {' '.join([Path(sys.executable).name, *sys.argv])}\n")

    # The machine is shared: every comparison is interleaved, round by round, and each figure
    # is the best round (the one least disturbed by the neighbours).
    rounds = 2 if args.quick else 3
    serial = InProcessBackend()
    rate_cases = paper_cases(n_rate)
    tiny = paper_cases(n_tiny, duration_s=1.0)
    best: dict[str, float] = {}

    def keep(name: str, value: float) -> None:
        best[name] = min(best.get(name, value), value)

    start = time.perf_counter()
    local1 = LocalBackend(workers=1)
    timed(tiny[:4], local1)
    local_start = time.perf_counter() - start
    timed(tiny[:4], serial)  # imports, the DBC, the first stub: not a case's cost
    try:
        for _ in range(rounds):
            keep("paper in-process", timed(rate_cases, serial))
            keep("paper local", timed(rate_cases, local1))
            keep("tiny in-process", timed(tiny, serial))
            keep("tiny local", timed(tiny, local1))
    finally:
        local1.close()
    # Dask last: its client's event-loop thread would share this process's GIL with the
    # in-process cases above. Its cases run in its worker process, not here.
    dask = None
    try:
        start = time.perf_counter()
        dask = DaskBackend("local", workers=1)
        timed(tiny[:4], dask)
        dask_start = time.perf_counter() - start
        for _ in range(rounds):
            keep("tiny dask", timed(tiny, dask))
    except Exception as error:  # the optional extra missing: say so, measure the rest
        print(f"dask not measured: {error}")
    finally:
        if dask is not None:
            dask.close()
    per_core = n_rate / min(best["paper in-process"], best["paper local"])
    print("| measurement | figure |\n|---|---|")
    for name in ("paper in-process", "paper local"):
        where = "this process" if name.endswith("in-process") else "one local worker"
        print(f"| paper run (315 s simulated), {where}, best of {rounds} × {n_rate} cases | "
              f"{n_rate / best[name]:.2f} cases/s ({best[name] / n_rate * 1e3:.0f} ms per "
              "case) |")
    base = best["tiny in-process"]
    print(f"| 1 s case in this process, best of {rounds} × {n_tiny} | "
          f"{base / n_tiny * 1e3:.1f} ms per case |")
    overheads = {"local processes": (best["tiny local"] - base) / n_tiny}
    if "tiny dask" in best:
        overheads["dask LocalCluster"] = (best["tiny dask"] - base) / n_tiny
    for name, extra in overheads.items():
        print(f"| {name}, 1 worker: added per case | {extra * 1e3:+.1f} ms |")
    print(f"| local processes: start 1 worker and run 4 cases | {local_start:.2f} s |")
    if dask is not None:
        print(f"| dask LocalCluster: start 1 worker and run 4 cases | {dask_start:.2f} s |")

    scale = paper_cases(n_scale)
    halves = (scale[: n_scale // 2], scale[n_scale // 2:])
    walls = {1: 0.0, 2: 0.0}
    with LocalBackend(workers=1) as one, LocalBackend(workers=2) as two:
        for backend in (one, two):
            timed(scale[:4], backend)  # warm: spawned, imported, a case each
        for half in halves:  # interleaved: a change of load hits both alike
            walls[1] += timed(half, one)
            walls[2] += timed(half, two)
    speedup = walls[1] / walls[2]
    print(f"| {n_scale} paper cases, 1 local worker | {walls[1]:.1f} s "
          f"({n_scale / walls[1]:.2f} cases/s) |")
    print(f"| {n_scale} paper cases, 2 local workers | {walls[2]:.1f} s "
          f"({n_scale / walls[2]:.2f} cases/s) |")
    print(f"| speed-up 1 → 2 workers | {speedup:.2f}× (efficiency {speedup / 2:.0%}) |")

    # A case on a 64-core cluster: the per-core time plus what Dask adds per case (measured
    # above on a warm worker; it is spent on the workers, in parallel), at the efficiency two
    # workers reached here. Cluster start-up and the scheduler's own per-task cost (of the
    # order of a millisecond, far below a case's) are left out.
    efficiency = min(speedup / 2, 1.0)
    dask_overhead = max(overheads.get("dask LocalCluster", 0.0), 0.0)
    per_case = 1.0 / per_core + dask_overhead
    estimate = 64 * efficiency / per_case
    print(f"| estimate, 64 cores on Dask | {estimate:.0f} cases/s = 64 × {efficiency:.2f} / "
          f"({1 / per_core * 1e3:.0f} + {dask_overhead * 1e3:.1f} ms); 1000 paper cases in "
          f"{1000 / estimate:.0f} s plus the cluster's start-up |")

if __name__ == "__main__":
    main()
