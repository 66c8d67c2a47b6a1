"""A sweep row the bench could not judge (a case inconclusive, aborted, incomplete or in error)
is drawn as undetermined in the sweep's page and figure, never as a failure."""

import dataclasses
import re

import pytest

from hil.report.html import sweep_report_html
from hil.report.plots import ROW_STYLES, sweep_figure
from hil.runner.sweep import summarise
from hil.study.engine import StudyCase, execute_case

UNDETERMINED = ("inconclusive", "aborted", "incomplete", "error")


@pytest.fixture(scope="module")
def judged():
    """One real case's result: the other cases are this one with another verdict."""
    result = execute_case(StudyCase("paper-step", "kf", 5.0, 1, duration_s=70))
    assert result.verdict == "pass" and result.values, result.error
    return result


def _sweep(judged, verdict: str) -> dict:
    """A sweep with a row that holds (kf ±5), one that fails (kf ±2.5) and one with a case of
    ``verdict`` beside a pass (ma ±5)."""
    def like(controller, deadband, seed, verdict, failed=()):
        case = dataclasses.replace(judged.case, controller=controller, deadband_lbf=deadband,
                                   seed=seed)
        return dataclasses.replace(judged, case=case, verdict=verdict, failed=failed,
                                   error="it broke" if verdict == "error" else None)

    results = [like("kf", 5.0, 1, "pass"), like("kf", 2.5, 1, "fail", ("stability.x",)),
               like("ma", 5.0, 1, "pass"), like("ma", 5.0, 2, verdict)]
    sweep = summarise(results, ["kf", "ma"], [5.0, 2.5])
    sweep.update(scenario="paper-step", seeds=2)
    return sweep


def _row_cell_class(page: str, controller: str, deadband: str) -> str:
    match = re.search(rf"<tr><td>{controller}</td><td>±{deadband} lbf</td>"
                      r"<td class=\"o-(\w+)\">", page)
    assert match, f"no row for {controller} ±{deadband}"
    return match.group(1)


@pytest.mark.parametrize("verdict", UNDETERMINED)
def test_the_page_says_undetermined_not_fail(judged, verdict):
    sweep = _sweep(judged, verdict)
    assert [r["holds"] for r in sweep["rows"]] == [True, False, None]
    page = sweep_report_html(sweep, b"")
    assert _row_cell_class(page, "KF", "5") == "pass"
    assert _row_cell_class(page, "KF", "2.5") == "fail"
    assert _row_cell_class(page, "MA", "5") == "undetermined"
    # The case itself, in the table of every run: its verdict, not drawn as a failure.
    assert f'<td class="o-undetermined">{verdict}</td>' in page
    assert f'<td class="o-fail">{verdict}</td>' not in page
    assert "td.o-undetermined {" in page  # styled: not left in the body text's colour


def test_the_figure_draws_an_undetermined_row_as_such(judged):
    pytest.importorskip("matplotlib")
    fig = sweep_figure(_sweep(judged, "inconclusive"))
    bars: dict[str, list] = {}
    for ax in fig.axes:
        for patch in ax.patches:
            bars.setdefault(patch.get_gid(), []).append(patch)
    assert set(bars) == {"kf:5:holds", "kf:2.5:fails", "ma:5:undetermined"}
    assert all(len(b) == 4 for b in bars.values())  # one bar per panel
    hatch = {gid: {p.get_hatch() for p in b} for gid, b in bars.items()}
    assert hatch["kf:2.5:fails"] == {ROW_STYLES[False]["hatch"]}
    assert hatch["ma:5:undetermined"] == {ROW_STYLES[None]["hatch"]}
    assert ROW_STYLES[None]["hatch"] != ROW_STYLES[False]["hatch"]
    marks = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert marks.count("?") == 4


def _fail_beside_unjudged(judged, verdict: str = "inconclusive") -> dict:
    """A sweep whose ma ±5 row has a failed case beside one of ``verdict`` and a pass."""
    def like(seed, verdict, failed=()):
        case = dataclasses.replace(judged.case, controller="ma", deadband_lbf=5.0, seed=seed)
        return dataclasses.replace(judged, case=case, verdict=verdict, failed=failed,
                                   error="it broke" if verdict == "error" else None)

    results = [like(1, "pass"), like(2, "fail", ("stability.x",)), like(3, verdict)]
    sweep = summarise(results, ["ma"], [5.0])
    sweep.update(scenario="paper-step", seeds=3)
    return sweep


@pytest.mark.parametrize("verdict", UNDETERMINED)
def test_a_failed_case_fails_its_row_whatever_the_others(judged, verdict):
    [row] = _fail_beside_unjudged(judged, verdict)["rows"]
    assert row["holds"] is False and row["failed"] == 1
    # The paper holds ma ±5: a failure there is a disagreement, not an undetermined row.
    assert row["paper_holds"] is True and row["agrees_with_paper"] is False
    assert row["errors"] + row["inconclusive"] == 1


def test_the_page_draws_a_failed_row_with_an_unjudged_case_as_failed(judged):
    sweep = _fail_beside_unjudged(judged)
    page = sweep_report_html(sweep, b"")
    assert _row_cell_class(page, "MA", "5") == "fail"
    assert "fails 1/3, 1 not judged" in page and "undetermined" not in page.split("<table>")[1]


def test_the_figure_draws_a_failed_row_with_an_unjudged_case_hatched_without_a_mark(judged):
    pytest.importorskip("matplotlib")
    fig = sweep_figure(_fail_beside_unjudged(judged))
    gids = {p.get_gid() for ax in fig.axes for p in ax.patches}
    assert gids == {"ma:5:fails"}
    hatches = {p.get_hatch() for ax in fig.axes for p in ax.patches}
    assert hatches == {ROW_STYLES[False]["hatch"]}
    marks = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert "?" not in marks and marks.count("✗") == 4


def test_the_terminal_table_and_exit_code_count_the_failure(judged):
    from rich.console import Console

    from hil.cli.sweep import exit_code, render_table

    sweep = _fail_beside_unjudged(judged)
    console = Console(width=200, record=True, color_system=None)
    console.print(render_table(sweep, 1.0))
    text = console.export_text()
    assert "fails 1/3, 1 not judged" in text and "undetermined" not in text
    assert exit_code(sweep["rows"]) == 1
    # Beside an undetermined row, the failure still decides: 1, not 2.
    other = _sweep(judged, "inconclusive")["rows"]
    assert exit_code(other[2:]) == 2
    assert exit_code(sweep["rows"] + other[2:]) == 1
