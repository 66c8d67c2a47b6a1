"""The paper's comparison: every controller at every deadband, over many draws, in parallel.

A sweep is a Monte-Carlo study (:mod:`hil.study`): draw ``j`` (its noise seed and sampled
parameters, from one root seed) runs at every (controller, deadband), each case one fast run on
its own in-process virtual bus, on local worker processes (one per core) or a Dask cluster. With
no uncertainty every draw is the nominal plant with its own noise seed, the paper's table.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from hil.scenarios import load_scenario
from hil.study.engine import CaseResult, make_cases, run_cases
from hil.study.seeds import draws
from hil.study.table import KEY_CHECKS, ResultsTable, result_row
from hil.study.uncertainty import Uncertainty

#: The paper's outcome (Figs. 9–12, section IV.B): which deadbands each controller holds. "The
#: smallest deadband the moving average filter would tolerate is +/- 5 lbs"; the Kalman filter
#: held +/- 1.25.
PAPER_HOLDS = {("ma", 7.0): True, ("ma", 5.0): True, ("ma", 2.5): False, ("ma", 1.25): False,
               ("kf", 7.0): True, ("kf", 5.0): True, ("kf", 2.5): True, ("kf", 1.25): True}

__all__ = ["KEY_CHECKS", "PAPER_HOLDS", "row_outcome", "run_sweep", "study_identity",
           "summarise"]


def study_identity(scenario: str, duration_s: float | None, root_seed: int,
                   uncertainty: Uncertainty,
                   limits: Mapping[str, float] | None = None) -> dict[str, Any]:
    """What decides every case's draw and result: a results table's header (limits only when
    a bench config sets some: a table judged by other limits is another study). The files
    behind the names count by content (:func:`hil.study.identity.study_inputs`)."""
    from hil.study.identity import study_inputs

    identity = {"scenario": str(scenario), "duration_s": duration_s, "root_seed": root_seed,
                "uncertainty": uncertainty.to_dict(), **study_inputs(scenario)}
    if limits:
        identity["limits"] = dict(sorted(limits.items()))
    return identity


def run_sweep(
    controllers: list[str],
    deadbands: list[float],
    seeds: int,
    *,
    scenario: str = "paper-step",
    duration_s: float | None = None,
    workers: int | None = None,
    root_seed: int = 0,
    uncertainty: Uncertainty | None = None,
    backend: Any = None,
    table: str | None = None,
    resume: bool = False,
    limits: Mapping[str, float] | None = None,
    on_result: Callable[[CaseResult], None] | None = None,
    on_start: Callable[[int, list[CaseResult]], None] | None = None,
    stop: Any = None,
) -> dict[str, Any]:
    """Run ``seeds`` draws of every (controller, deadband) and summarise each pair.

    Args:
        uncertainty: over the scenario's own ``[uncertainty]``, name by name.
        backend: a :mod:`hil.study.backends` backend (default: local processes, ``workers``
            of them; one runs in this process).
        table: stream every finished case to this ``.jsonl`` file; ``resume`` continues it,
            running only the cases it lacks.
        on_start: called with the number of cases and those the table already holds.
        on_result: called for each case as it finishes.
        limits: check name -> bound for every case (a bench config's), over the scenario's.
        stop: set it to end the study early; Ctrl-C does too. Either way the result says
            ``complete: false`` and holds the cases that finished.
    """
    from hil.study.backends import open_backend
    from hil.study.parameters import check_corners

    loaded = load_scenario(scenario)
    merged = (loaded.uncertainty or Uncertainty()).merged(uncertainty or Uncertainty())
    if merged:
        from hil.plant.profile import load_plant_profile

        check_corners(load_plant_profile(loaded.plant),
                      {n: d.support() for n, d in merged.distributions},
                      has_depth_profile=loaded.disturbances.has_depth_profile,
                      source=str(scenario))
    cases = make_cases(scenario=str(scenario), controllers=controllers, deadbands_lbf=deadbands,
                       draws=draws(merged, root_seed, range(seeds)), duration_s=duration_s,
                       limits=limits)
    identity = study_identity(scenario, duration_s, root_seed, merged, limits)
    store = ResultsTable(table, identity, resume=resume) if table else None
    start = time.perf_counter()
    results: dict[str, CaseResult] = {}
    complete = False
    own = backend is None
    try:
        previous = store.finished() if store else {}
        results = {c.key: previous[c.key] for c in cases if c.key in previous}
        todo = [c for c in cases if c.key not in results]
        if on_start is not None:
            on_start(len(cases), list(results.values()))

        def finished(result: CaseResult) -> None:
            results[result.case.key] = result
            if store is not None:
                store.append(result)
            if on_result is not None:
                on_result(result)

        if todo:
            backend = backend if backend is not None else open_backend(None, workers or (
                1 if len(todo) == 1 else None))
            run_cases(todo, backend=backend, on_result=finished, stop=stop)
        complete = len(results) == len(cases)
    except KeyboardInterrupt:
        complete = False
    finally:
        if own and backend is not None:
            backend.close()
        if store is not None:
            store.close()
    ordered = [results[c.key] for c in cases if c.key in results]
    # The paper's verdicts are its own run's: the paper's scenario, whole, on the nominal plant.
    paper_run = (not merged and str(scenario) == "paper-step" and duration_s is None
                 and not limits)
    out = summarise(ordered, controllers, deadbands, nominal=paper_run)
    out.update({
        "scenario": scenario, "seeds": seeds, "root_seed": root_seed,
        "uncertainty": merged.to_dict(), "complete": complete,
        "cases_total": len(cases), "cases_finished": len(ordered),
        "study_wall_s": time.perf_counter() - start,
        "backend": getattr(backend, "name", "in-process") if backend is not None else None,
        "table": table,
    })
    return out


def summarise(results: Sequence[CaseResult], controllers: Sequence[str],
              deadbands: Sequence[float], *, nominal: bool = True) -> dict[str, Any]:
    """Per-case rows and one summary row per (controller, deadband) with any cases.

    The paper's verdicts are compared only on its nominal plant (``nominal``): under
    uncertainty a pair that fails some draws says nothing against the paper.
    """
    rows_out = [result_row(r) for r in results]
    rows = []
    for controller in controllers:
        for deadband in deadbands:
            mine = [r for r in rows_out
                    if r["controller"] == controller and r["deadband_lbf"] == float(deadband)]
            if not mine:
                continue
            passed = sum(r["verdict"] == "pass" for r in mine)
            failed = sum(r["verdict"] == "fail" for r in mine)
            cycling = sum((r["stability.limit_cycle_segments"] or 0) > 0 for r in mine)
            paper = PAPER_HOLDS.get((controller, float(deadband))) if nominal else None
            errors = sum(r["verdict"] == "error" for r in mine)
            # One failed case fails the row, whatever the others: a failure is evidence
            # against the controller that no unjudged case can take back. A row holds only
            # if every case passed; with no failure and a case in error, inconclusive,
            # aborted or incomplete it is undetermined (None), never a "holds" nor a "fails"
            # that agrees with the paper.
            holds = False if failed else (True if passed == len(mine) else None)
            rows.append({
                "controller": controller, "deadband_lbf": deadband, "runs": len(mine),
                "passed": passed, "failed": failed, "pass_rate": passed / len(mine),
                "errors": errors,
                # Every other case the bench could not judge: inconclusive, aborted, incomplete.
                "inconclusive": len(mine) - passed - failed - errors,
                "limit_cycling_runs": cycling, "holds": holds, "paper_holds": paper,
                "agrees_with_paper": None if paper is None or holds is None
                else paper == holds,
                **{f"median_{k}": _median([r[k] for r in mine])
                   for k in ("openings", *KEY_CHECKS)},
            })
    return {"cases": rows_out, "rows": rows}


def row_outcome(row: dict[str, Any]) -> str:
    """A sweep row's outcome in words: ``holds 3/3``, ``fails 1/3, 1 not judged``,
    ``undetermined: 1/3 not judged``. Not judged: error, inconclusive, aborted, incomplete."""
    runs = row["runs"]
    unjudged = row["errors"] + row["inconclusive"]
    if row["holds"]:
        return f"holds {row['passed']}/{runs}"
    if row["holds"] is False:
        failed = row.get("failed", runs - row["passed"] - unjudged)
        return f"fails {failed}/{runs}" + (f", {unjudged} not judged" if unjudged else "")
    return f"undetermined: {unjudged}/{runs} not judged"


def _median(values: list[Any]) -> float:
    known = [v for v in values if v is not None]
    return float(statistics.median(known)) if known else float("nan")
