"""Each check is declared once (``hil/checks/specs.py``): what evaluate() reports, the default
limits, what a bus observer cannot judge, the dashboard's bounds and docs/checks.md all agree
with the declarations."""

from __future__ import annotations

import dataclasses
import fnmatch
import math
import re
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

import hil.checks.specs
from hil.checks import (
    BENCH_SELF_CHECK,
    DEFAULT_LIMITS,
    RUN_DEADBAND,
    SPECS,
    Limit,
    Outcome,
    Verdict,
    evaluate,
    limit_bound,
    resolve_limits,
    verdict,
)
from hil.errors import ConfigError
from hil.observer import needs_plant
from hil.runner.run import RunOptions, run_bench

DOCS = Path(__file__).resolve().parents[2] / "docs" / "checks.md"
FAMILIES = {spec.family for spec in SPECS.values()}


@pytest.fixture(scope="module")
def runs():
    """Records of short fast runs of the paper's experiment, with each controller."""
    return {ctl: run_bench(RunOptions(controller=ctl, deadband_lbf=2.5, duration_s=120.0,
                                      seed=1)).loop.record
            for ctl in ("ma", "kf")}


def expected_names(*, estimate: bool, bus: bool, dropped: bool = False) -> list[str]:
    """``bus``: with the rejected frames given (the provenance checks are always judged);
    ``dropped``: with the receiver's dropped frames given (a bus that can count them)."""
    return [name for name, spec in SPECS.items()
            if (estimate or spec.family != "estimate")
            and (bus or name != "bus.rejected_frames")
            and (dropped or name != "bus.receive_dropped_frames")]


def assert_as_declared(measurements, names, deadband_lbf):
    got = [m.name for m in measurements]
    assert not [n for n, k in Counter(got).items() if k > 1], "a check reported twice"
    assert got == names
    for m in measurements:
        spec = SPECS[m.name]
        assert m.unit == spec.unit, m.name
        if spec.informational:
            assert m.limit is None and m.outcome is Outcome.INFO, m.name
        else:
            assert m.limit is not None and m.limit.op == spec.op, m.name
            # A fault check in a run without faults is not applicable: no value, info, why.
            assert m.outcome is not Outcome.INFO or (
                math.isnan(m.value) and m.detail.startswith("not applicable")), m.name
            default = spec.default.at(deadband_lbf) if spec.default is RUN_DEADBAND \
                else spec.default
            assert m.limit == default, m.name


@pytest.mark.parametrize("controller", ["ma", "kf"])
def test_evaluate_reports_exactly_the_declared_checks(runs, controller):
    record = runs[controller]
    assert not np.all(np.isnan(record.estimate_lbf))
    assert_as_declared(evaluate(record), expected_names(estimate=True, bus=False), 2.5)


def test_a_record_with_rejected_frames_adds_the_bus_check(runs):
    measurements = evaluate(runs["kf"], rejected={"crc": 2, "unknown_id": 1})
    assert_as_declared(measurements, expected_names(estimate=True, bus=True), 2.5)
    assert measurements[-1].value == 3 and measurements[-1].detail == "crc: 2, unknown_id: 1"


def test_a_bus_that_counts_its_drops_adds_the_dropped_check(runs):
    """A receiver that dropped frames leaves the record incomplete: never a pass, never a
    fail on what it did not see (the missed reply may be one it dropped)."""
    clean = evaluate(runs["kf"], rejected={}, receive_dropped=0)
    assert_as_declared(clean, expected_names(estimate=True, bus=True, dropped=True), 2.5)
    assert verdict(clean) is Verdict.PASS
    lossy = evaluate(runs["kf"], rejected={}, receive_dropped=7)
    dropped = lossy[-1]
    assert dropped.name == "bus.receive_dropped_frames" and dropped.outcome is Outcome.FAIL
    assert dropped.value == 7 and "7 frames" in dropped.detail and "docs/performance.md" in \
        dropped.detail
    assert verdict(lossy) is Verdict.INCONCLUSIVE
    # Whatever else failed: the record is incomplete, whoever it would blame.
    strict = evaluate(runs["kf"], {"valves.max_opens_per_min": 0}, rejected={},
                      receive_dropped=7)
    assert verdict(strict) is Verdict.INCONCLUSIVE
    assert verdict(evaluate(runs["kf"], {"valves.max_opens_per_min": 0}, rejected={},
                            receive_dropped=0)) is Verdict.FAIL


def test_a_record_without_an_estimate_reports_no_estimate_checks(runs):
    record = runs["ma"]
    blind = dataclasses.replace(record, estimate_lbf=np.full_like(record.estimate_lbf, np.nan))
    assert_as_declared(evaluate(blind, rejected={}), expected_names(estimate=False, bus=True),
                       2.5)


def test_overrides_keep_the_declared_direction(runs):
    measurements = evaluate(runs["kf"], {"valves.min_on_time_s": 0.2, "gas.waste_ratio": 9})
    by_name = {m.name: m for m in measurements}
    assert by_name["valves.min_on_time_s"].limit == Limit(">=", 0.2)
    assert by_name["gas.waste_ratio"].limit == Limit("<=", 9.0)


def test_each_estimate_check_mirrors_a_stability_check():
    stability = {n.partition(".")[2]: s for n, s in SPECS.items() if s.family == "stability"}
    estimate = {n.partition(".")[2]: s for n, s in SPECS.items() if s.family == "estimate"}
    assert estimate.keys() == stability.keys()
    for figure, spec in estimate.items():
        assert spec.unit == stability[figure].unit and spec.informational, figure


def test_specs_are_well_formed():
    source = Path(hil.checks.specs.__file__).read_text(encoding="utf-8")
    for name, spec in SPECS.items():
        assert re.fullmatch(r"[a-z]+\.[a-z0-9_]+", name), name
        assert spec.doc and "\n" not in spec.doc, name
        # Written out whole, so that grep finds where a check is declared.
        assert f'"{name}"' in source, name
    assert BENCH_SELF_CHECK in SPECS and not SPECS[BENCH_SELF_CHECK].informational
    assert {s.name for s in SPECS.values() if s.informational} == {
        *(n for n in SPECS if n.startswith("estimate.")), "bus.rejected_frames"}


def test_the_default_limits_are_the_judged_specs():
    assert list(DEFAULT_LIMITS) == [n for n, s in SPECS.items() if not s.informational]
    assert DEFAULT_LIMITS["stability.rms_error_lbf"] is None
    assert DEFAULT_LIMITS["valves.min_on_time_s"] == Limit(">=", 0.05)
    limits = resolve_limits(deadband_lbf=1.25)
    assert limits["stability.rms_error_lbf"] == Limit("<=", 1.25)
    with pytest.raises(ConfigError, match=r"no check named 'estimate\.rms_error_lbf'"):
        resolve_limits({"estimate.rms_error_lbf": 1.0})
    with pytest.raises(ConfigError, match=r"no check named 'bus\.rejected_frames'"):
        resolve_limits({"bus.rejected_frames": 1})


def _needs_plant_before_the_specs(name: str) -> str | None:
    """The observer's rule before the specs: name prefixes, written out here to pin it."""
    only = "which is not on the bus (only the bench knows it)"
    if name.startswith(("stability.", "faults.")):  # faults.*: declared with them (issue 9)
        return f"needs the true plant force, {only}"
    if name.startswith("gas."):
        return f"needs the cylinder's air, {only}"
    if name == "plant.off_bottom_s":
        return f"needs the plant state, {only}"
    return None


@pytest.mark.parametrize("name", list(SPECS))
def test_what_needs_the_plant_is_what_it_was(name):
    assert needs_plant(name) == _needs_plant_before_the_specs(name)
    assert bool(SPECS[name].needs_plant) == (needs_plant(name) is not None)


def test_limit_bound_for_a_view():
    assert limit_bound({}, "valves.max_opens_per_min") == 10.0
    assert limit_bound({"valves.max_opens_per_min": 4}, "valves.max_opens_per_min") == 4.0
    assert limit_bound({}, "valves.min_on_time_s") == 0.05
    for name in ("stability.rms_error_lbf", "estimate.rms_error_lbf", "bus.rejected_frames",
                 "no.such_check"):
        assert math.isnan(limit_bound({}, name)), name


def _doc_limit(spec) -> str:
    if spec.informational:
        return "info"
    sign = {"<=": "≤", ">=": "≥"}[spec.op]
    return f"{sign} the deadband" if spec.default is RUN_DEADBAND \
        else f"{sign} {spec.default.bound:g}"


def _doc_table() -> list[list[str]]:
    rows = [line for line in DOCS.read_text(encoding="utf-8").splitlines()
            if line.startswith("| `")]
    return [[cell.strip() for cell in row.strip().strip("|").split("|")] for row in rows]


def test_docs_table_lists_every_spec_with_its_unit_and_default_limit():
    rows = _doc_table()
    assert [row[0] for row in rows] == [f"`{name}`" for name in SPECS]
    for (_, unit, limit, what), spec in zip(rows, SPECS.values(), strict=True):
        assert (unit, limit, what) == (spec.unit, _doc_limit(spec), spec.doc), spec.name


def test_docs_name_no_check_that_is_not_a_spec():
    quoted = re.findall(r"`([^`\s]+)`", DOCS.read_text(encoding="utf-8"))
    # A file (`bus.blf`, `stability.py`) is no check, though its stem may be a family's name.
    named = [q for q in quoted if q.partition(".")[0] in FAMILIES and "." in q
             and not re.search(r"\.(py|blf|asc|log|csv|json|toml|md|html)$", q)]
    assert named, "docs/checks.md names no check at all"
    for name in named:
        if "*" in name:
            assert fnmatch.filter(SPECS, name), name
        else:
            assert name in SPECS, name


def test_docs_list_the_checks_a_bus_log_cannot_judge():
    text = " ".join(DOCS.read_text(encoding="utf-8").split())
    start = text.index("Judged from a bus log alone")
    paragraph = text[start:text.index(". ", start)]
    listed = set()
    for pattern, needs in re.findall(r"`([a-z]+\.[a-z0-9_*]+)` \(([^)]+)\)", paragraph):
        names = fnmatch.filter(SPECS, pattern)
        assert names and {SPECS[n].needs_plant for n in names} == {needs}, pattern
        listed.update(names)
    assert listed == {n for n, s in SPECS.items() if s.needs_plant}
