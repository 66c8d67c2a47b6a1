"""How ``hil tune`` runs its cases: through the study engine (:mod:`hil.study.engine`), so a
tune spends its cases under the same uncertainty, seeds and backends as ``hil sweep``.

This is the default :data:`hil.study.tune.Evaluate`: ``StudyCases(...)(deadband_lbf, indices)``.
Case ``i`` is the study's draw ``i`` (:func:`hil.study.seeds.draw`: its load-cell noise seed and
its sampled parameters, from ``SeedSequence(root_seed)``) at every deadband, so outcomes depend
on neither the number of workers, nor the backend, nor the order cases finish in. With no
uncertainty every case runs the nominal plant and only the noise differs.

``records(outcomes) -> [RunRecord]`` runs those cases again (the same case gives the same run)
for the report's time-series views; :func:`hil.report.tune.write_tune_report` uses it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hil.checks import RunRecord
from hil.runner.controller import STUB_CONTROLLERS as CONTROLLERS
from hil.study.tune import CaseOutcome


def _record_of(case: Any) -> RunRecord:
    from hil.runner.run import run_unstalled
    from hil.study.engine import case_options

    # As the case was judged: a run the host stalled is run again, not drawn as the controller's.
    return run_unstalled(case_options(case)).loop.record


def _finite(value: Any) -> float | None:
    # A figure that is not a number (a hold never settled) is null in JSON, never NaN.
    return float(value) if value is not None and math.isfinite(value) else None


class StudyCases:
    """Runs tune's cases on the study engine.

    Args:
        controller: ``ma`` or ``kf``.
        scenario: a scenario name or path.
        root_seed: the seed every case's seed and parameters are derived from.
        workers: worker processes (default one per core; 1 runs in this process).
        duration_s: cut each run short.
        uncertainty: the distributions cases draw from (default: the scenario's own
            ``[uncertainty]``, else none: every case nominal).
        dask: a Dask scheduler address or ``local[:N]`` (:func:`hil.study.backends.open_backend`).
        limits: a bench config's limits (under the scenario's), as ``hil sweep`` and ``hil run``
            judge by them.
    """

    def __init__(self, controller: str, *, scenario: str | Path = "paper-step",
                 root_seed: int = 0, workers: int | None = None,
                 duration_s: float | None = None, uncertainty: Any = None,
                 dask: str | None = None, limits: dict[str, float] | None = None) -> None:
        from hil.scenarios import load_scenario
        from hil.study.uncertainty import Uncertainty

        self.controller = controller
        self.scenario = str(scenario)
        self.root_seed = root_seed
        self.workers = workers
        self.duration_s = duration_s
        own = getattr(load_scenario(self.scenario), "uncertainty", None) or Uncertainty()
        self.uncertainty = own.merged(uncertainty) if uncertainty else own
        self.dask = dask
        self.limits = tuple(sorted((limits or {}).items()))
        self._backend: Any = None

    def check(self, deadbands: Sequence[float]) -> None:
        """Refuse, before any case runs, what no case could run: an unknown controller or
        scenario, a band or duration the scenario and the DBC cannot take, draws the plant
        cannot take.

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

    def _draw(self, index: int) -> Any:
        from hil.study.seeds import draw

        return draw(self.uncertainty, self.root_seed, index)

    def seed(self, index: int) -> int:
        return self._draw(index).seed

    def _cases(self, deadband_lbf: float, indices: Sequence[int]) -> list[Any]:
        from hil.study.engine import StudyCase

        out = []
        for index in indices:
            d = self._draw(index)
            out.append(StudyCase(self.scenario, self.controller, deadband_lbf, d.seed,
                                 d.parameters, self.duration_s, d.index, self.limits))
        return out

    def _open(self) -> Any:
        if self._backend is None:
            from hil.study.backends import open_backend

            self._backend = open_backend(self.dask, self.workers)
            self._backend.__enter__()
        return self._backend

    def __call__(self, deadband_lbf: float, indices: Sequence[int]) -> list[CaseOutcome]:
        """Run cases ``indices`` at ``deadband_lbf`` (:data:`hil.study.tune.Evaluate`).

        Raises:
            KeyboardInterrupt: on Ctrl-C, after the cases that finished (the batch is lost).
        """
        from hil.runner.sweep import KEY_CHECKS
        from hil.study.engine import run_cases

        cases = self._cases(deadband_lbf, indices)
        results = run_cases(cases, backend=self._open())
        if len(results) < len(cases):  # stopped part-way: a partial batch is no batch
            raise KeyboardInterrupt
        broken = next((r for r in results if r.verdict == "error"), None)
        if broken is not None:
            # A case the bench could not run says nothing of the controller: counted as a
            # failure it would make "no band qualifies" the controller's.
            from hil.errors import ConfigError

            raise ConfigError(f"a case could not run ({broken.case.command()}): {broken.error}")
        return [
            CaseOutcome(
                deadband_lbf, index, r.case.seed, r.verdict, tuple(r.failed),
                parameters=dict(r.case.parameters),
                figures={"openings": float(r.openings),
                         **{k: _finite(r.values.get(k)) for k in KEY_CHECKS}},
                command=r.case.command())
            for index, r in zip(indices, results, strict=True)]

    def records(self, outcomes: Sequence[CaseOutcome]) -> list[RunRecord]:
        """Run these cases again for their records (the same case gives the same run)."""
        return [_record_of(self._cases(o.deadband_lbf, [o.index])[0]) for o in outcomes]

    def close(self) -> None:
        """Stop the workers."""
        if self._backend is not None:
            backend, self._backend = self._backend, None
            backend.__exit__(None, None, None)

    def __enter__(self) -> StudyCases:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


#: The name tune's first version gave it.
LocalCases = StudyCases
