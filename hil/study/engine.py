"""The study engine: run many cases, each a fast run, on any backend, with identical results.

API (what ``hil sweep`` and ``hil tune`` call)::

    cases = make_cases(scenario="paper-step", controllers=["kf"], deadbands_lbf=[1.25, 2.5],
                       draws=draws(uncertainty, root_seed, range(200)))
    with open_backend(None, workers=2) as backend:      # or "local:2", "tcp://host:8786"
        results = run_cases(cases, backend=backend, on_result=print, stop=None)

    run_cases(cases: Sequence[StudyCase], *, backend: Backend | None = None,
              on_result: Callable[[CaseResult], None] | None = None,
              stop: threading.Event | None = None) -> list[CaseResult]

- :class:`StudyCase` is plain, picklable data: scenario, controller, deadband_lbf, seed,
  parameters (name → value, :mod:`hil.study.parameters`), duration_s, and ``draw`` (the index of
  the draw it came from, :mod:`hil.study.seeds`).
- :class:`CaseResult` holds the case, its ``verdict`` (``pass``, ``fail``, ``inconclusive`` or
  ``error`` for a case that could not run, with ``error`` saying why), ``failed`` (the names of
  the failed checks), ``values`` (every check's value, None where nothing could be measured),
  ``openings`` and ``wall_s``. Everything but ``wall_s`` and the wall-clock checks
  (:data:`WALL_CLOCK_CHECKS`: the host's own reply latency) is a function of the case alone.
- ``run_cases`` returns the finished results in the order of ``cases``; ``on_result`` is called
  in the calling thread for each as it finishes (in finishing order). Setting ``stop`` ends the
  study promptly (running cases stop at their next sample and are dropped, never reported):
  the list then holds only the cases that finished. Ctrl-C does the same and then raises
  KeyboardInterrupt, after ``on_result`` has seen every finished case.
- ``backend`` (default: in-process, one case after the other) is reusable across calls:
  a search that runs cases in rounds keeps its workers (:mod:`hil.study.backends`).
"""

from __future__ import annotations

import contextlib
import math
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from hil.errors import HilError
from hil.study.seeds import Draw

#: Checks whose value is the host's wall-clock time even on the simulated clock: the stub's
#: reply latency as this machine delivered it. Left out when two runs of a case are compared.
WALL_CLOCK_CHECKS = frozenset({"timing.response_latency_p99_ms", "timing.loadcell_gap_max_s"})


@dataclass(frozen=True)
class StudyCase:
    """One run of a study: plain data, picklable, the same on every worker."""

    scenario: str
    controller: str
    deadband_lbf: float
    seed: int
    parameters: Mapping[str, float] = field(default_factory=dict)
    duration_s: float | None = None
    draw: int = 0
    #: a bench config's limits: check name -> bound over the defaults, under the scenario's.
    limits: tuple[tuple[str, float], ...] = ()

    @property
    def key(self) -> str:
        """The case's identity in a study's results table (controller, deadband, draw)."""
        return f"{self.controller}|{self.deadband_lbf!r}|{self.draw}"

    def command(self) -> str:
        """The ``hil run`` command line that repeats this case on its own."""
        parts = ["hil run", f"--scenario {self.scenario}", f"--controller {self.controller}",
                 f"--deadband {self.deadband_lbf:g}", f"--seed {self.seed}"]
        if self.duration_s is not None:
            parts.append(f"--duration {self.duration_s:g}")
        parts += [f"--param {name}={value!r}" for name, value in sorted(self.parameters.items())]
        return " ".join(parts)


@dataclass(frozen=True)
class CaseResult:
    """What one case gave: verdict, failed checks and every check's value."""

    case: StudyCase
    verdict: str
    failed: tuple[str, ...] = ()
    values: Mapping[str, float | None] = field(default_factory=dict)
    openings: int = 0
    wall_s: float = 0.0
    error: str | None = None

    @property
    def passed(self) -> bool:
        return self.verdict == "pass"

    def outcome(self) -> tuple:
        """Everything a run of this case must repeat: all but the wall-clock figures."""
        values = {k: v for k, v in self.values.items() if k not in WALL_CLOCK_CHECKS}
        return (self.case, self.verdict, self.failed, values, self.openings, self.error)

    def same_outcome(self, other: CaseResult) -> bool:
        """Whether two runs of a case agree on everything but the wall-clock figures."""
        return self.outcome() == other.outcome()


def make_cases(
    *,
    scenario: str,
    controllers: Iterable[str],
    deadbands_lbf: Iterable[float],
    draws: Sequence[Draw],
    duration_s: float | None = None,
    limits: Mapping[str, float] | None = None,
) -> list[StudyCase]:
    """Every (controller, deadband, draw), in that nesting: draw ``j`` at every pair."""
    judged_by = tuple(sorted((limits or {}).items()))
    return [StudyCase(str(scenario), c, float(d), dr.seed, dict(dr.parameters), duration_s,
                      dr.index, judged_by)
            for c in controllers for d in deadbands_lbf for dr in draws]


def case_options(case: StudyCase) -> Any:
    """The :class:`~hil.runner.run.RunOptions` of one case: a fast run of its scenario,
    controller, band, seed and parameters, judged with its limits."""
    from hil.runner.run import RunOptions

    return RunOptions(scenario=case.scenario, controller=case.controller,
                      deadband_lbf=case.deadband_lbf, seed=case.seed,
                      duration_s=case.duration_s, fast=True,
                      overrides=dict(case.parameters), bench_limits=dict(case.limits))


def execute_case(case: StudyCase, stop: Any = None) -> CaseResult:
    """Run one case (in whatever process this is) and reduce it to a :class:`CaseResult`.

    ``stop`` is anything with ``is_set()`` (a threading or multiprocessing Event). A setup
    error the case's parameters cause (a cylinder below ambient at that depth) is the
    verdict ``error``, never a pass.
    """
    from hil.runner.run import run_unstalled

    try:
        result = run_unstalled(case_options(case), stop=stop)
    except HilError as error:
        return CaseResult(case, "error", error=str(error))
    values = {m.name: (m.value if math.isfinite(m.value) else None)
              for m in result.measurements}
    opens = next((m.extra for m in result.measurements
                  if m.name == "valves.max_opens_per_min"), {}) or {}
    return CaseResult(
        case, result.verdict.value, tuple(m.name for m in result.failures()), values,
        int(opens.get("fill_opens", 0) + opens.get("vent_opens", 0)),
        float(result.report["durations"]["wall_s"]))


def run_cases(
    cases: Sequence[StudyCase],
    *,
    backend: Any = None,
    on_result: Callable[[CaseResult], None] | None = None,
    stop: threading.Event | None = None,
) -> list[CaseResult]:
    """Run ``cases`` on ``backend``; see the module docstring for the contract."""
    from hil.study.backends import InProcessBackend

    if backend is None:
        backend = InProcessBackend()
    stop = stop if stop is not None else threading.Event()
    cases = list(cases)
    finished: dict[int, CaseResult] = {}
    stream = backend.run(cases, stop)
    try:
        for position, result in stream:
            if result.verdict == "aborted":
                if stop.is_set():
                    continue  # stopped on purpose: not a finished case
                # Only Ctrl-C in this very process aborts a run nobody stopped.
                raise KeyboardInterrupt
            if position in finished:
                continue  # a backend that retried a case: the first answer counts, once
            finished[position] = result
            if on_result is not None:
                on_result(result)
            if stop.is_set():
                break
    except KeyboardInterrupt:
        stop.set()
        with contextlib.suppress(KeyboardInterrupt):
            stream.close()
        raise
    finally:
        stream.close()
    return [finished[i] for i in sorted(finished)]
