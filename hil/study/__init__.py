"""Studies over many runs: Monte-Carlo under uncertain plant, sensor and mission parameters,
per-case seeds from one root seed, an engine that runs cases on local processes or a Dask
cluster, confidence bounds on pass rates and the ``hil tune`` search.

- :mod:`hil.study.parameters`: the parameters a study may vary and how a run applies them.
- :mod:`hil.study.uncertainty`: their distributions, read from a scenario or study file.
- :mod:`hil.study.seeds`: one :class:`~hil.study.seeds.Draw` (seed and parameters) per case.
- :mod:`hil.study.engine`: ``run_cases(cases, backend=...)``, the one entry point.
- :mod:`hil.study.backends`: in-process, local processes, Dask.
- :mod:`hil.study.table`: the results table a study streams to, and ``--resume``.
- :mod:`hil.study.progress`: a progress bar on a terminal, plain lines in a pipe.
- :mod:`hil.study.confidence`: binomial bounds on a pass rate.
- :mod:`hil.study.tune`: ``hil tune``'s search for the smallest deadband that holds.

User guides: ``docs/studies.md``, ``docs/tune.md``.
"""
