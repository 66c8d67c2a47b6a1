"""The loop's reaction times (command received -> applied to the plant, real time) are kept in
bounded memory: a 7-day run at 10 Hz replies six million times, and a list of them all was
tens of MB for one p99. Up to :data:`EXACT_MAX` replies the figures are np.percentile's of
every value, as before; beyond, a log-spaced histogram gives them within 0.1 %."""

from __future__ import annotations

import dataclasses
import tracemalloc

import numpy as np
import pytest

from hil.runner.loop import _Run


def _store():
    # What a run's state starts with (the loop appends one per reply; LoopResult hands it on).
    return next(f for f in dataclasses.fields(_Run) if f.name == "reaction_s").default_factory()


def test_a_week_of_replies_holds_bounded_memory():
    values = np.random.default_rng(1).lognormal(np.log(3e-4), 0.6, 600_000).tolist()
    store = _store()
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for value in values:
            store.append(value)
        held = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert held < 1_500_000, f"{held / 1e6:.1f} MB for {len(values)} replies"
    assert len(store) == len(values)
    exact = np.percentile(values, [50, 99])
    got = [store.percentile(50), store.percentile(99)]
    assert got == pytest.approx(exact, rel=1e-3)


def test_an_ordinary_runs_figures_are_exactly_as_before():
    from hil.runner.reaction import EXACT_MAX

    rng = np.random.default_rng(2)
    for n in (1, 2, 7, 3000, EXACT_MAX):
        values = rng.exponential(2e-4, n).tolist()
        store = _store()
        for value in values:
            store.append(value)
        for q in (0, 50, 99, 100):
            assert store.percentile(q) == float(np.percentile(values, q)), (n, q)
    assert len(_store()) == 0


def test_the_histogram_keeps_the_extremes_and_odd_values():
    from hil.runner.reaction import EXACT_MAX

    store = _store()
    values = [0.0, 5e-9, 3e-4, 2e4] + [1e-3] * EXACT_MAX
    for value in values:
        store.append(value)
    assert store.percentile(0) == 0.0 and store.percentile(100) == 2e4
    assert store.percentile(50) == pytest.approx(1e-3, rel=1e-3)
