"""The paper's comparison: every controller at every deadband, over several seeds, in parallel.

Each case is one fast run on its own in-process virtual bus, in a worker process (both cores).
"""

from __future__ import annotations

import contextlib
import itertools
import multiprocessing
import os
import statistics
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

from hil.runner.run import RunOptions, run_bench

#: The paper's outcome (Figs. 9–12, section IV.B): which deadbands each controller holds. "The
#: smallest deadband the moving average filter would tolerate is +/- 5 lbs"; the Kalman filter
#: held +/- 1.25.
PAPER_HOLDS = {("ma", 7.0): True, ("ma", 5.0): True, ("ma", 2.5): False, ("ma", 1.25): False,
               ("kf", 7.0): True, ("kf", 5.0): True, ("kf", 2.5): True, ("kf", 1.25): True}
#: Figures carried into the table, by check name.
KEY_CHECKS = (
    "stability.limit_cycle_segments",
    "stability.max_overshoot_lbf",
    "stability.rms_error_lbf",
    "valves.max_opens_per_min",
    "gas.waste_ratio",
)


@dataclass(frozen=True)
class Case:
    """One run of the sweep."""

    scenario: str
    controller: str
    deadband_lbf: float
    seed: int
    duration_s: float | None = None
    limits: tuple[tuple[str, float], ...] = ()  # check name -> bound (the bench config's)


def run_case(case: Case) -> dict[str, Any]:
    """Run one case; return its verdict and key figures (plain data, picklable)."""
    result = run_bench(RunOptions(
        scenario=case.scenario, controller=case.controller, deadband_lbf=case.deadband_lbf,
        seed=case.seed, duration_s=case.duration_s, fast=True, limits=dict(case.limits)))
    figures = {name: result.check(name).value for name in KEY_CHECKS}
    opens = result.check("valves.max_opens_per_min").extra
    return {
        "controller": case.controller, "deadband_lbf": case.deadband_lbf, "seed": case.seed,
        "verdict": result.verdict.value, "failed": [m.name for m in result.failures()],
        "openings": opens.get("fill_opens", 0) + opens.get("vent_opens", 0),
        "wall_s": result.report["durations"]["wall_s"], **figures,
    }


def _pin_worker(counter) -> None:
    """Give each worker process a core of its own, in turn: ``one_core`` then keeps the run on
    it (choosing by pid alone, two workers could land on one core and the other sit idle)."""
    if not hasattr(os, "sched_setaffinity"):
        return
    cpus = sorted(os.sched_getaffinity(0))
    with counter.get_lock():
        index = counter.value
        counter.value += 1
    with contextlib.suppress(OSError):
        os.sched_setaffinity(0, {cpus[index % len(cpus)]})


def run_sweep(
    controllers: list[str],
    deadbands: list[float],
    seeds: int,
    *,
    scenario: str = "paper-step",
    duration_s: float | None = None,
    workers: int | None = None,
    limits: dict[str, float] | None = None,
) -> dict[str, Any]:
    """Run every (controller, deadband, seed) and summarise each (controller, deadband)."""
    judged_by = tuple(sorted((limits or {}).items()))
    cases = [Case(scenario, c, d, s, duration_s, judged_by)
             for c, d, s in itertools.product(controllers, deadbands, range(seeds))]
    workers = workers or min(len(cases), os.cpu_count() or 1)
    if workers > 1:
        counter = multiprocessing.Value("i", 0)
        with ProcessPoolExecutor(max_workers=workers, initializer=_pin_worker,
                                 initargs=(counter,)) as pool:
            results = list(pool.map(run_case, cases))
    else:
        results = [run_case(c) for c in cases]
    rows = []
    for controller, deadband in itertools.product(controllers, deadbands):
        mine = [r for r in results
                if r["controller"] == controller and r["deadband_lbf"] == deadband]
        passed = sum(r["verdict"] == "pass" for r in mine)
        cycling = sum(r["stability.limit_cycle_segments"] > 0 for r in mine)
        paper = PAPER_HOLDS.get((controller, float(deadband)))
        holds = passed == len(mine)
        rows.append({
            "controller": controller, "deadband_lbf": deadband, "runs": len(mine),
            "passed": passed, "limit_cycling_runs": cycling, "holds": holds,
            "paper_holds": paper,
            "agrees_with_paper": None if paper is None else paper == holds,
            **{f"median_{k}": statistics.median(r[k] for r in mine)
               for k in ("openings", *KEY_CHECKS)},
        })
    return {"scenario": scenario, "seeds": seeds, "cases": results, "rows": rows}
