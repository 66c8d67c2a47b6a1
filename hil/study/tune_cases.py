"""How ``hil tune`` runs its cases today: the paper's plant and scenario, one nominal set of
parameters, each case its own load-cell noise seed, in local worker processes.

This is the default :data:`hil.study.tune.Evaluate`: ``LocalCases(...)(deadband_lbf, indices)``.
Case ``i`` runs with :func:`case_seed(root_seed, i) <case_seed>` at every deadband, the ``i``-th
child of ``numpy.random.SeedSequence(root_seed)``, so outcomes depend on neither the number of
workers nor the order cases finish in.

Plugging in the study engine (uncertainty, Dask) is a function of the same shape: map each
index to the engine's case ``i`` (its sampled parameters and seed) at the given deadband, run
those, and turn each row into a :class:`~hil.study.tune.CaseOutcome` with the parameters and a
``hil run`` command that repeats it::

    def evaluate(deadband_lbf, indices):
        rows = engine.run(study.at(deadband_lbf=deadband_lbf), indices)
        return [CaseOutcome(deadband_lbf, r.index, r.seed, r.verdict, tuple(r.failed),
                            r.parameters, r.figures, r.command) for r in rows]

A runner may also offer ``records(outcomes) -> [RunRecord]`` (run those cases again
for the report's time-series views); :func:`hil.report.tune.write_tune_report` uses it if given.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import shlex
import signal
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from hil.checks import RunRecord
from hil.study.tune import CaseOutcome

#: The stub controllers tune can run (an external controller is not restarted per case).
CONTROLLERS = ("ma", "kf")


def case_seed(root_seed: int, index: int) -> int:
    """Case ``index``'s seed: the ``index``-th child ``SeedSequence(root_seed).spawn`` gives,
    as one 64-bit integer (what ``hil run --seed`` takes)."""
    child = np.random.SeedSequence(root_seed, spawn_key=(index,))
    return int(child.generate_state(1, np.uint64)[0])


def _die_with_parent() -> None:
    """Linux: end this worker when the tune process dies, even by SIGKILL (a pool's workers
    otherwise wait on their queue for ever, and a killed search would leave them running)."""
    with contextlib.suppress(Exception):
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGTERM))


def _init_worker(counter: Any) -> None:
    # Ctrl-C is the parent's to handle: it cancels what has not started and waits for the
    # running cases (each well under a second), instead of every worker printing a traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()
    from hil.runner.sweep import _pin_worker

    _pin_worker(counter)


def _record_of(case: Any) -> RunRecord:
    from hil.runner.run import RunOptions, run_bench

    return run_bench(RunOptions(
        scenario=case.scenario, controller=case.controller, deadband_lbf=case.deadband_lbf,
        seed=case.seed, duration_s=case.duration_s, fast=True)).loop.record


def _finite(value: Any) -> float | None:
    # A figure that is not a number (a hold never settled) is null in JSON, never NaN.
    return float(value) if value is not None and math.isfinite(value) else None


class LocalCases:
    """Runs tune's cases with :func:`hil.runner.sweep.run_case` on local worker processes.

    Args:
        controller: ``ma`` or ``kf``.
        scenario: a scenario name or path.
        root_seed: the seed every case's seed is derived from.
        workers: worker processes (default one per core; 1 runs in this process).
        duration_s: cut each run short.
    """

    def __init__(self, controller: str, *, scenario: str | Path = "paper-step",
                 root_seed: int = 0, workers: int | None = None,
                 duration_s: float | None = None) -> None:
        self.controller = controller
        self.scenario = str(scenario)
        self.root_seed = root_seed
        self.workers = workers or os.cpu_count() or 1
        self.duration_s = duration_s
        self._pool: ProcessPoolExecutor | None = None

    def check(self, deadbands: Sequence[float]) -> None:
        """Refuse, before any case runs, what no case could run: an unknown controller or
        scenario, a band or duration the scenario and the DBC cannot take.

        Raises:
            ConfigError: naming the option.
        """
        from hil.errors import ConfigError
        from hil.plant.profile import load_plant_profile
        from hil.protocol import load_codec
        from hil.runner.run import RunOptions, prepare
        from hil.scenarios import check_run_fits

        if self.controller not in CONTROLLERS:
            raise ConfigError(f"got {self.controller!r}; tune runs the stub controllers "
                              f"{', '.join(CONTROLLERS)}", field="--controller")
        codec = load_codec()
        for deadband in deadbands:
            scenario, band = prepare(RunOptions(scenario=self.scenario, deadband_lbf=deadband,
                                                duration_s=self.duration_s))
            rate = load_plant_profile(scenario.plant).loadcell.sample_rate_hz
            try:
                check_run_fits(scenario, rate, band, codec)
            except ConfigError as error:
                field = {"deadband_lbf": "--deadbands", "duration_s": "--duration"}.get(
                    error.field or "", error.field)
                raise ConfigError(error.message, source=error.source, field=field) from None

    def seed(self, index: int) -> int:
        return case_seed(self.root_seed, index)

    def command(self, deadband_lbf: float, seed: int) -> str:
        """The ``hil run`` that repeats one case."""
        parts = ["hil", "run", "--scenario", self.scenario, "--controller", self.controller,
                 "--deadband", f"{deadband_lbf:g}", "--seed", str(seed)]
        if self.duration_s is not None:
            parts += ["--duration", f"{self.duration_s:g}"]
        return shlex.join(parts)

    def _cases(self, deadband_lbf: float, seeds: Sequence[int]) -> list[Any]:
        from hil.runner.sweep import Case

        return [Case(self.scenario, self.controller, deadband_lbf, s, self.duration_s)
                for s in seeds]

    def _map(self, fn: Any, items: list[Any]) -> list[Any]:
        if self.workers <= 1 or len(items) <= 1:
            return [fn(item) for item in items]
        if self._pool is None:
            counter = multiprocessing.Value("i", 0)
            self._pool = ProcessPoolExecutor(max_workers=self.workers,
                                             initializer=_init_worker, initargs=(counter,))
        return list(self._pool.map(fn, items))

    def __call__(self, deadband_lbf: float, indices: Sequence[int]) -> list[CaseOutcome]:
        """Run cases ``indices`` at ``deadband_lbf`` (:data:`hil.study.tune.Evaluate`)."""
        from hil.runner.sweep import KEY_CHECKS, run_case

        seeds = [self.seed(i) for i in indices]
        rows = self._map(run_case, self._cases(deadband_lbf, seeds))
        return [
            CaseOutcome(
                deadband_lbf, index, seed, row["verdict"], tuple(row["failed"]),
                parameters={},
                figures={k: _finite(row[k]) for k in ("openings", *KEY_CHECKS)},
                command=self.command(deadband_lbf, seed))
            for index, seed, row in zip(indices, seeds, rows, strict=True)]

    def records(self, outcomes: Sequence[CaseOutcome]) -> list[RunRecord]:
        """Run these cases again for their records (the same seed gives the same run)."""
        return self._map(_record_of, [self._cases(o.deadband_lbf, [o.seed])[0]
                                      for o in outcomes])

    def close(self) -> None:
        """Stop the workers: cases not started are dropped, running ones finish."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> LocalCases:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
