"""What the dashboard reads of its source is declared (``DashboardSource``), and a source that
lacks a member is refused by name instead of showing a default."""

from __future__ import annotations

import dataclasses
import io
import re
import types
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from hil.dashboard import Dashboard, DashboardSource, missing_members
from hil.observer import observe_log
from hil.runner.run import RunOptions, run_bench

LOG = Path(__file__).parents[2] / "fixtures" / "logs" / "paper-step-field-kf.log"
MEMBERS = [*DashboardSource.__annotations__, "snapshot"]


def _view() -> Dashboard:
    return Dashboard(Console(file=io.StringIO(), force_terminal=True, width=120, height=40),
                     keys=False)


def test_both_sources_declare_everything_the_dashboard_reads():
    seen = []
    run_bench(RunOptions(controller="kf", duration_s=2), on_loop=seen.append)
    observer = observe_log(LOG)
    for source in (seen[0], observer):
        assert isinstance(source, DashboardSource), missing_members(source)
        assert missing_members(source) == []
    # the members' meaning, as the view needs it
    assert seen[0].has_true_force is True and observer.has_true_force is False
    assert seen[0].scenario is not None and observer.scenario is None
    assert {"builder", "limits", "has_true_force", "snapshot"} <= set(MEMBERS)


def _without(source: object, name: str) -> types.SimpleNamespace:
    """A stand-in for ``source`` with every declared member but ``name``."""
    return types.SimpleNamespace(**{m: getattr(source, m) for m in MEMBERS if m != name})


@pytest.mark.parametrize("name", MEMBERS)
def test_a_source_lacking_a_member_is_refused_by_name(name):
    observer = observe_log(LOG)
    whole = _without(observer, "")
    assert isinstance(whole, DashboardSource)
    partial = _without(observer, name)
    assert not isinstance(partial, DashboardSource)
    assert missing_members(partial) == [name]
    view = _view()
    with pytest.raises(TypeError, match=rf"has no {name} \(see DashboardSource\)"):
        view.attach(partial)
    view.close()


def test_a_renamed_attribute_fails_the_frame_instead_of_showing_a_default():
    observer = observe_log(LOG)
    view = _view()
    view._source = _without(observer, "")
    assert "no true force on the bus" in view.render().plain
    view._source = _without(observer, "has_true_force")  # as if renamed
    with pytest.raises(AttributeError, match="has_true_force"):
        view.render()


def test_the_live_record_is_the_builders_own_record():
    builder = observe_log(LOG).builder
    built = builder.build()
    live = builder.build_from(np.asarray(builder.rows, dtype=float))
    for field in dataclasses.fields(built):
        a, b = getattr(built, field.name), getattr(live, field.name)
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), field.name
        else:
            assert a == b or (a != a and b != b), field.name
    # half the rows: a record of those only, ending where they end
    half = builder.build_from(np.asarray(builder.rows[: len(builder.rows) // 2], dtype=float))
    assert half.samples == len(builder.rows) // 2
    assert half.duration_s == pytest.approx(half.t_s[-1] + builder.sample_period_s)


def test_a_limit_that_is_no_check_is_shown_not_drawn_over():
    # A test's limits reach the loop unchecked (the run's evaluation refuses them at the end):
    # the view must keep drawing, keep the valid override and say what is wrong.
    observer = observe_log(LOG)
    observer.limits = {"valves.max_opens_per_min": 4, "valves.no_such_check": 1}
    view = _view()
    view._source = observer
    frame = view.render().plain
    assert "/min (≤ 4)" in frame
    assert re.search(r"not judged:[^╯]*\bdashboard\b", frame)
    assert "no check named 'valves.no_such_check'" in view._checks[0].detail


def test_a_box_of_unjudged_checks_never_reads_all_passing():
    # The checks box of a view whose live checks could not be judged must not say "all passing"
    # (a false pass on the screen); it says how many were not judged.
    observer = observe_log(LOG)
    observer.limits = {"valves.no_such_check": 1}
    view = _view()
    view._source = observer
    frame = view.render().plain
    assert "all passing" not in frame
    assert "none judged yet" in frame
