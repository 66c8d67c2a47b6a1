"""The plugin's pytest hooks: markers and skips, the report header, JUnit properties and the
terminal summary of failed tests' checks."""

from __future__ import annotations

import json
import math
import re
from collections.abc import Generator

import pytest

from hil.checks.measurement import format_figure
from hil.pytest_plugin import hookspec
from hil.pytest_plugin.options import resolve_options
from hil.pytest_plugin.result import (
    INFO,
    PASSED,
    PROPERTY_PREFIX,
    RUN,
    TEST_CHECKS,
    parse_name_values,
)
from hil.pytest_plugin.session import (
    FEATURES,
    HIL_FIXTURES,
    HIL_SESSION,
    FailedTest,
    HilSession,
    get_session,
)

REPORTER_NAME = "vbs_hil_reporter"
#: Markers that change what a run plays rather than whether it can run.
MARKERS = {"hil_fault": "hil_fault(SPEC, ...): every hil_run of the test plays these faults "
           "(KIND@START[+DURATION][:k=v,...], see `hil faults`)"}
_PROPERTY = re.compile(rf"^{PROPERTY_PREFIX}(?:\[(\d+)\])?:(.+)$")


def pytest_addhooks(pluginmanager: pytest.PytestPluginManager) -> None:
    pluginmanager.add_hookspecs(hookspec)


def pytest_configure(config: pytest.Config) -> None:
    known = {line.split(":", 1)[0].split("(", 1)[0].strip() for line in config.getini("markers")}
    for name, text in {**FEATURES, **MARKERS}.items():
        if name not in known:
            config.addinivalue_line("markers", f"{name}: {text}")
    config.stash[HIL_SESSION] = HilSession(config, resolve_options(config))
    config.pluginmanager.register(HilReporter(config), REPORTER_NAME)


def pytest_unconfigure(config: pytest.Config) -> None:
    reporter = config.pluginmanager.get_plugin(REPORTER_NAME)
    if reporter is not None:
        config.pluginmanager.unregister(reporter)


def pytest_report_header(config: pytest.Config) -> list[str]:
    session = get_session(config)
    options = session.options
    lines = [f"hil: {options.describe()}"]
    if options.bench_config is not None:
        lines.append(f"hil: bench config {options.bench_config}")
    lines.append(f"hil: artefacts under {options.out}" if options.out
                 else "hil: artefacts in each test's tmp_path (keep them with --hil-out DIR)")
    if options.dashboard and getattr(config, "workerinput", None) is None and (
        config.getoption("numprocesses", None)
    ):
        lines.append("hil: --hil-dashboard is not shown under xdist (workers have no terminal)")
    return lines


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Tests that use the bench get the ``hil`` marker (so ``-m "not hil"`` leaves them out);
    a test marked with a feature this bench lacks is skipped, with the reason (labgrid style)."""
    session = get_session(config)
    hil_mark = pytest.mark.hil
    for item in items:
        if HIL_FIXTURES.intersection(getattr(item, "fixturenames", ())) and (
            item.get_closest_marker("hil") is None
        ):
            item.add_marker(hil_mark)
        reasons = []
        for feature in FEATURES:
            if item.get_closest_marker(feature) is not None:
                why = session.missing(feature)
                if why is not None:
                    reasons.append(why)
        if reasons:
            item.add_marker(pytest.mark.skip(reason="; ".join(dict.fromkeys(reasons))))
    if any(item.get_closest_marker("hil") is not None
           and item.get_closest_marker("skip") is None for item in items):
        why = session.check_bus()
        if why is not None:
            # One error for the session, before the first test: every test would fail alike.
            raise pytest.UsageError(
                f"hil: the bench's bus cannot be opened, so no HIL test can run.\n{why}")


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(
    item: pytest.Item, call: pytest.CallInfo
) -> Generator[None, pytest.TestReport, pytest.TestReport]:
    """Every check goes into ``item.user_properties`` (the JUnit XML's properties) before the
    report of each phase is made. After the teardown's, the test's checks are let go: pytest
    keeps every item to the end of the session, and the properties say all they said."""
    checks = item.stash.get(TEST_CHECKS, None)
    if checks is not None:
        checks.flush(item.user_properties)
        if call.when == "teardown":
            del item.stash[TEST_CHECKS]
    return (yield)


def _checks_from(properties: list[tuple[str, object]]) -> FailedTest:
    failed = FailedTest("")
    for name, value in properties:
        match = _PROPERTY.match(str(name))
        if not match:
            continue
        run = int(match.group(1) or 1)
        key = match.group(2)
        if key in (PASSED, INFO):
            outcome = "pass" if key == PASSED else "info"
            failed.checks += [(f"{run}", {"name": check, "value": figure, "outcome": outcome})
                              for check, figure in parse_name_values(str(value))]
            continue
        try:
            data = json.loads(str(value))
        except ValueError:
            continue
        if key == RUN:
            failed.runs.append({**data, "index": run})
        else:
            failed.checks.append((f"{run}", data))
    return failed


def format_check(d: dict) -> str:
    """A check from its JSON property, as :meth:`Measurement.summary` writes it."""
    value = d.get("value")
    shown = "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) \
        else format_figure(float(value), 6)
    text = f"{d['name']} = {shown}" + (f" {d['unit']}" if d.get("unit") else "")
    if d.get("limit"):
        text += f" (limit {d['limit']})"
    text += f": {str(d.get('outcome', '')).upper()}"
    if d.get("outcome") == "fail":
        if d.get("at_s") is not None:
            text += f" at t = {d['at_s']:.1f} s"
        if d.get("detail"):
            text += f"; {d['detail']}"
    return text


class HilReporter:
    """Collects the checks of failed tests and lists them at the end of the session.

    Registered as a plugin object in ``pytest_configure`` (its methods are hooks). Under xdist
    it runs on the controller too, which rebuilds the checks from the reports' properties.
    """

    def __init__(self, config: pytest.Config):
        self.config = config
        self.failed: list[FailedTest] = []

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        if not report.failed or report.when not in ("setup", "call"):
            return
        found = _checks_from(report.user_properties)
        if found.runs or found.checks:
            found.nodeid = report.nodeid
            self.failed.append(found)

    def pytest_terminal_summary(self, terminalreporter) -> None:
        if not self.failed:
            return
        verbose = self.config.get_verbosity() > 0
        tr = terminalreporter
        tr.write_sep("=", "hil checks of failed tests")
        for test in self.failed:
            tr.write_line(test.nodeid)
            runs = {str(r["index"]): r for r in test.runs}
            for index in dict.fromkeys([*runs, *(i for i, _ in test.checks)]):
                run = runs.get(index)
                checks = [d for i, d in test.checks if i == index]
                failed = [d for d in checks if d.get("outcome") == "fail"]
                if run is not None:
                    tr.write_line(f"  {run['description']}: verdict {run['verdict']}, "
                                  f"{len(failed)} of {len(checks)} checks failed")
                for d in checks if verbose else failed:
                    tr.write_line(f"    {format_check(d)}", red=d.get("outcome") == "fail")
                if run is not None and run.get("out_dir"):
                    tr.write_line(f"    files: {run['out_dir']}")
