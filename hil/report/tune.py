"""``hil tune``'s HTML report: the pass-rate curve with its confidence band, per deadband the
paper's time-series view of a typical and of the worst case, and every failed case with the
``hil run`` command that repeats it.

A single file like every report here (:mod:`hil.report.html`): inline CSS, images as base64
PNG, no scripts, nothing fetched from the network.
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from hil.checks import RunRecord
from hil.report.html import _e, _img, _page
from hil.report.plots import DPI, FIGSIZE, PlotUnavailableError, error_plot, have_matplotlib, png

#: The figure ranking a band's cases: the typical case has its median, the worst its largest
#: (after the cases that failed the most checks).
RANK_FIGURE = "stability.rms_error_lbf"
#: Bands given a time-series view, nearest the answer first (each costs two re-runs).
MAX_VIEWED_BANDS = 6
MAX_FAILED_ROWS = 500
COLOURS = {"ma": "#e08214", "kf": "#2166ac"}
MARKERS = {"qualifies": "o", "fails": "x", "undecided": "s"}


class RecordSource(Protocol):
    """What can run cases again for their records (``StudyCases`` does)."""

    def records(self, outcomes: Sequence[Any]) -> list[RunRecord]: ...


def curve_plot(summaries: Sequence[dict[str, Any]], *, title: str = "") -> bytes:
    """Pass rate against deadband (log scale) per controller: each band's rate with its
    two-sided interval as a bar and a shaded band, the one-sided lower bound that decides it
    (a band qualifies when that bound reaches the target, drawn as a line), the answer marked."""
    if not have_matplotlib():
        raise PlotUnavailableError("plots need matplotlib: pip install 'vbs-hil[plot]'")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(FIGSIZE[0], FIGSIZE[1] * 0.7), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    targets = set()
    for i, summary in enumerate(summaries):
        controller = summary.get("controller", f"#{i}")
        colour = COLOURS.get(controller, f"C{i}")
        rows = sorted(summary["curve"], key=lambda r: r["deadband_lbf"])
        x = np.array([r["deadband_lbf"] for r in rows])
        rate = np.array([r["pass_rate"] for r in rows])
        low = np.array([r["interval"][0] for r in rows])
        high = np.array([r["interval"][1] for r in rows])
        level = f"{summary['confidence']:.0%}"
        ax.fill_between(x, low, high, color=colour, alpha=0.15, lw=0,
                        label=f"{controller.upper()} two-sided {level} interval")
        ax.plot(x, rate, color=colour, lw=1.0, alpha=0.7)
        ax.errorbar(x, rate, yerr=[rate - low, high - rate], fmt="none", ecolor=colour,
                    capsize=3, lw=1.0)
        bound = np.array([r["lower_bound"] for r in rows])
        ax.plot(x, bound, "^", color=colour, ms=5, alpha=0.8,
                label=f"{controller.upper()} one-sided lower bound (decides)")
        for status, marker in MARKERS.items():
            mine = [j for j, r in enumerate(rows) if r["status"] == status]
            if mine:
                ax.plot(x[mine], rate[mine], marker, color=colour, ms=7,
                        mfc="white" if status == "undecided" else colour,
                        label=f"{controller.upper()} {status}")
        for r in rows:
            ax.annotate(f"n={r['cases']}", (r["deadband_lbf"], r["interval"][0]),
                        xytext=(0, -14), textcoords="offset points", ha="center",
                        fontsize=7, color=colour)
        answer = summary.get("smallest_stable_deadband_lbf")
        if answer is not None:
            ax.axvline(answer, color=colour, ls=":", lw=1.5,
                       label=f"{controller.upper()} smallest stable ±{answer:g} lbf")
        targets.add(summary["target_pass_rate"])
    for target in sorted(targets):
        ax.axhline(target, color="#d73027", ls="--", lw=1.0, label=f"target {target:g}")
    ax.set_xscale("log")
    bands = sorted({r["deadband_lbf"] for s in summaries for r in s["curve"]})
    if bands:
        ax.set_xticks(bands, [f"{b:g}" for b in bands], rotation=45 if len(bands) > 10 else 0)
        ax.minorticks_off()
    # Zoom in when every interval is high (a sign-off curve lives between 0.9 and 1).
    lows = [r["interval"][0] for s in summaries for r in s["curve"]] + sorted(targets)
    ax.set_ylim(-0.05 if min(lows, default=0.0) < 0.5 else min(lows) - 0.05, 1.03)
    ax.set_xlabel("deadband (± lbf, log scale)")
    ax.set_ylabel("pass rate")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right", ncols=2)
    ax.set_title(title or "pass rate per deadband, with confidence intervals")
    return png(fig)


def _figure(case: dict[str, Any]) -> float:
    value = case.get("figures", {}).get(RANK_FIGURE)
    return float("nan") if value is None else float(value)


def typical_and_worst(cases: Sequence[dict[str, Any]]) -> tuple[dict[str, Any], dict[str, Any]]:
    """A band's typical case (the median of :data:`RANK_FIGURE`, among the cases with the
    band's most common verdict) and its worst (most failed checks, then the largest figure)."""
    verdicts = statistics.multimode(c["verdict"] for c in cases)
    common = [c for c in cases if c["verdict"] == verdicts[0]]
    ranked = sorted(common, key=lambda c: (np.nan_to_num(_figure(c), nan=np.inf), c["index"]))
    typical = ranked[(len(ranked) - 1) // 2]
    worst = max(cases, key=lambda c: (c["verdict"] != "pass", len(c["failed"]),
                                      np.nan_to_num(_figure(c), nan=-np.inf), -c["index"]))
    return typical, worst


def _viewed_bands(summary: dict[str, Any]) -> list[float]:
    bands = sorted(r["deadband_lbf"] for r in summary["curve"])
    answer = summary.get("smallest_stable_deadband_lbf")
    centre = answer if answer is not None else (bands[-1] if bands else 0.0)
    near = sorted(bands, key=lambda b: (abs(np.log(b / centre)), b))[:MAX_VIEWED_BANDS]
    return sorted(near)


def _outcome(case: dict[str, Any]) -> Any:
    from hil.study.tune import CaseOutcome

    return CaseOutcome(case["deadband_lbf"], case["index"], case["seed"], case["verdict"],
                       tuple(case["failed"]), case.get("parameters", {}),
                       case.get("figures", {}), case.get("command", ""))


def _curve_table(summary: dict[str, Any]) -> str:
    answer = summary.get("smallest_stable_deadband_lbf")
    out = ["<table><tr><th>deadband</th><th>cases</th><th>passed</th><th>pass rate</th>"
           f"<th>{summary['confidence']:.0%} interval</th><th>one-sided lower bound</th>"
           "<th>status</th><th>checks failing most</th></tr>"]
    css = {"qualifies": "o-pass", "fails": "o-fail", "undecided": "o-info"}
    for r in sorted(summary["curve"], key=lambda r: r["deadband_lbf"]):
        low, high = r["interval"]
        checks = ", ".join(f"{c['check']} ({c['cases']})" for c in r["failing_checks"][:4])
        mark = " ◀ answer" if r["deadband_lbf"] == answer else ""
        out.append(
            f"<tr><td>±{r['deadband_lbf']:g} lbf{mark}</td><td class=\"num\">{r['cases']}</td>"
            f"<td class=\"num\">{r['passed']}</td>"
            f"<td class=\"num\">{100 * r['pass_rate']:.1f} %</td>"
            f"<td class=\"num\">{100 * low:.1f} – {100 * high:.1f} %</td>"
            f"<td class=\"num\">{100 * r['lower_bound']:.1f} %</td>"
            f"<td class=\"{css.get(r['status'], '')}\">{_e(r['status'])}</td>"
            f"<td>{_e(checks or '-')}</td></tr>")
    out.append("</table>")
    return "\n".join(out)


def _failed_table(cases: Sequence[dict[str, Any]]) -> str:
    failed = [c for c in cases if c["verdict"] != "pass"]
    if not failed:
        return "<p>No case failed.</p>"
    out = [f"<p>{len(failed)} case(s) did not pass"
           + (f"; the first {MAX_FAILED_ROWS} are listed" if len(failed) > MAX_FAILED_ROWS
              else "") + ". Each command runs the case again, with the same result.</p>",
           "<table><tr><th>deadband</th><th>case</th><th>seed</th><th>verdict</th>"
           "<th>failed checks</th><th>parameters</th><th>run it again</th></tr>"]
    for c in sorted(failed, key=lambda c: (c["deadband_lbf"], c["index"]))[:MAX_FAILED_ROWS]:
        params = ", ".join(f"{k} = {v}" for k, v in c.get("parameters", {}).items())
        out.append(
            f"<tr><td>±{c['deadband_lbf']:g}</td><td class=\"num\">{c['index']}</td>"
            f"<td class=\"num\">{c['seed']}</td><td class=\"o-fail\">{_e(c['verdict'])}</td>"
            f"<td>{_e(', '.join(c['failed']) or '-')}</td><td>{_e(params or 'nominal')}</td>"
            f"<td><code>{_e(c.get('command', ''))}</code></td></tr>")
    out.append("</table>")
    return "\n".join(out)


def _sentence(text: str) -> str:
    return text[:1].upper() + text[1:]


def tune_report_html(summary: dict[str, Any], curve: bytes,
                     views: Sequence[tuple[str, str, bytes]], note: str = "") -> str:
    """The page: the answer, the curve and its table, the time-series views, failed cases."""
    controller = summary.get("controller", "?").upper()
    answer = summary.get("smallest_stable_deadband_lbf")
    title = f"vbs-hil tune: {controller} on {summary.get('scenario', '')}"
    verdict = ("none in the range" if answer is None else f"±{answer:g} lbf")
    css = "pass" if answer is not None and summary.get("decided") else (
        "fail" if answer is None else "inconclusive")
    body = [f"<h1>{_e(title)}</h1>",
            f"<p>Smallest stable deadband: <span class=\"verdict {css}\">{_e(verdict)}</span>"
            + ("" if summary.get("decided") else " (not settled)") + "</p>",
            f"<p>{_e(_sentence(summary.get('reason', '')))}.</p>",
            (f"<p>The paper's smallest stable band for {controller} (one field run per band, "
             f"section IV.B): ±{summary['paper_smallest_stable_deadband_lbf']:g} lbf.</p>"
             if summary.get("paper_smallest_stable_deadband_lbf") is not None else ""),
            f"<p>Target: pass rate at least {summary['target_pass_rate']:g} with "
            f"{summary['confidence']:.0%} one-sided confidence ({_e(summary['method'])}); at "
            f"most {summary['max_cases_per_deadband']} cases a band, {summary['budget']} in all; "
            f"{summary['cases_used']} used"
            + (f" in {summary['wall_s']:.0f} s" if summary.get("wall_s") else "")
            + f"; root seed {_e(summary.get('root_seed'))}. A case passes only with verdict "
            "pass: inconclusive counts as not passing.</p>",
            f"<p class=\"note\">{_e(_sentence(summary.get('assumption', '')))}. Case <i>i</i> "
            "is the same draw (seed, parameters) at every band.</p>",
            "<h2>pass-rate curve</h2>", _img(curve, "pass-rate curve"), _curve_table(summary)]
    if views or note:
        body.append("<h2>typical and worst case per deadband</h2>")
        body.append("<p>The paper's Figs. 9-12 view: force minus setpoint with the ±deadband, "
                    "the setpoint, the valves. Typical: the median RMS error among the band's "
                    "most common verdict; worst: the most failed checks, then the largest RMS "
                    "error.</p>")
        if note:
            body.append(f"<p class=\"note\">{_e(note)}</p>")
        for heading, text, data in views:
            body.append(f"<h3>{_e(heading)}</h3><p><code>{_e(text)}</code></p>"
                        f"{_img(data, heading)}")
    body.append("<h2>failed cases</h2>" + _failed_table(summary.get("cases", [])))
    return _page(title, body)


def write_tune_report(summary: dict[str, Any], out: str | Path, *,
                      runner: RecordSource | None = None) -> Path:
    """Write the HTML report of a ``hil tune`` result (its ``--json`` summary).

    Args:
        runner: runs cases again for the time-series views; without one (or if it cannot),
            the page says so and shows the curve and the tables.

    Raises:
        PlotUnavailableError: without matplotlib.
    """
    curve = curve_plot([summary])
    cases = summary.get("cases", [])
    views: list[tuple[str, str, bytes]] = []
    note = ""
    chosen: list[tuple[str, dict[str, Any]]] = []
    for band in _viewed_bands(summary):
        mine = [c for c in cases if c["deadband_lbf"] == band]
        if not mine:
            continue
        typical, worst = typical_and_worst(mine)
        chosen.append(("typical", typical))
        if worst is not typical:
            chosen.append(("worst", worst))
    if chosen and runner is not None and hasattr(runner, "records"):
        records = runner.records([_outcome(c) for _, c in chosen])
        controller = summary.get("controller", "?").upper()
        for (kind, case), record in zip(chosen, records, strict=True):
            heading = (f"±{case['deadband_lbf']:g} lbf, {kind}: case {case['index']}, "
                       f"{case['verdict']}"
                       + (f" ({', '.join(case['failed'])})" if case["failed"] else ""))
            views.append((heading, case.get("command", ""),
                          error_plot(record, title=f"{controller} {heading}")))
    elif chosen:
        note = "No time-series views: these cases were not run again for their records."
    page = tune_report_html(summary, curve, views, note)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(out)
    return out
