"""Single-file HTML reports: inline CSS, images as base64 PNG, no scripts, no links out.

A report opens from a USB stick on a ship's laptop: nothing in it refers to the network.
"""

from __future__ import annotations

import base64
import html
import math
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from hil.checks import Measurement, Verdict
from hil.recorded import RecordedRun, load

# hil run's last step lives there now (with the process that draws the page after a fast run);
# kept importable from here.
from hil.report.after_run import report_after_run  # noqa: F401
from hil.report.plots import (
    PlotUnavailableError,
    error_plot,
    force_plot,
    have_matplotlib,
    sweep_plot,
)
from hil.runner.recorder import HTML_NAME

REPORT_HTML = HTML_NAME

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 2em auto;
       max-width: 1240px; color: #222; padding: 0 1em; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; } h2 { font-size: 1.15em; margin-top: 1.6em; }
.verdict { padding: 0.1em 0.5em; border-radius: 0.3em; color: white; font-weight: bold; }
.pass { background: #1a9850; } .fail { background: #d73027; }
.inconclusive, .aborted, .incomplete { background: #f46d43; }
table { border-collapse: collapse; font-size: 0.9em; }
th, td { border-bottom: 1px solid #ddd; padding: 0.25em 0.6em; text-align: left;
         vertical-align: top; }
th { background: #f4f4f4; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
td.o-pass { color: #1a9850; font-weight: bold; } td.o-fail { color: #d73027; font-weight: bold; }
td.o-info { color: #777; } td.o-undetermined { color: #b35806; font-weight: bold; }
.meta td:first-child { color: #555; } img { max-width: 100%; height: auto; border: 1px solid #eee; }
code, pre { font-family: ui-monospace, "SFMono-Regular", Menlo, Consolas, monospace;
            background: #f6f6f6; padding: 0.1em 0.3em; }
.note { color: #8c510a; }
"""


def _e(value: Any) -> str:
    return html.escape("" if value is None else str(value), quote=True)


def _img(data: bytes, alt: str) -> str:
    encoded = base64.b64encode(data).decode("ascii")
    return f'<img src="data:image/png;base64,{encoded}" alt="{_e(alt)}">'


def _page(title: str, body: Iterable[str]) -> str:
    stamp = time.strftime("%Y-%m-%d %H:%M:%S")
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        f"<title>{_e(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        + "\n".join(body)
        + f"\n<p style=\"color:#999;font-size:0.8em\">made by vbs-hil on {_e(stamp)}</p>\n"
        "</body>\n</html>\n"
    )


def _value(value: float | None, unit: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    from hil.checks.measurement import format_figure

    return f"{format_figure(value)} {unit}"


def checks_table(checks: list[dict[str, Any]]) -> str:
    """The checks as an HTML table (``Measurement.to_dict`` rows)."""
    out = ["<table>", "<tr><th>check</th><th>value</th><th>limit</th><th>outcome</th>"
           "<th>at t</th><th>detail</th></tr>"]
    for c in checks:
        outcome = c.get("outcome", "")
        at = c.get("at_s")
        out.append(
            f"<tr><td><code>{_e(c['name'])}</code></td>"
            f"<td class=\"num\">{_e(_value(c.get('value'), c.get('unit', '')))}</td>"
            f"<td>{_e(c.get('limit') or '')}</td>"
            f"<td class=\"o-{_e(outcome)}\">{_e(outcome)}</td>"
            f"<td class=\"num\">{'' if at is None else f'{at:.1f} s'}</td>"
            f"<td>{_e(c.get('detail', ''))}</td></tr>")
    out.append("</table>")
    return "\n".join(out)


def _rows(pairs: Iterable[tuple[str, Any]]) -> str:
    return "<table class=\"meta\">" + "".join(
        f"<tr><td>{_e(k)}</td><td>{_e(v)}</td></tr>" for k, v in pairs if v not in (None, "")
    ) + "</table>"


def run_report_html(run: RecordedRun, measurements: list[Measurement], verdict: str,
                    images: list[tuple[str, str, bytes]]) -> str:
    """The HTML page of one run: what ran, the verdict, every check, the figures."""
    report = run.report or {}
    scenario = report.get("scenario", {})
    controller = report.get("controller", {})
    durations = report.get("durations", {})
    bus = report.get("bus", {})
    name = scenario.get("name") or run.source.name
    kind = controller.get("kind", "?")
    deadband = controller.get("deadband_lbf")
    title = f"vbs-hil run: {name} · {kind}" + (f" · ±{deadband:g} lbf" if deadband else "")
    # The checks as judged now, from the files: a stored report may belong to another moment.
    checks = [m.to_dict() for m in measurements]
    body = [f"<h1>{_e(title)} <span class=\"verdict {_e(verdict)}\">{_e(verdict)}</span></h1>"]
    if scenario.get("description"):
        body.append(f"<p>{_e(scenario['description'])}</p>")
    speed = durations.get("speed_vs_real_time")
    body.append(_rows([
        ("source", str(run.source)),
        ("created", report.get("created")),
        ("controller", controller.get("description")),
        ("plant", scenario.get("plant")),
        ("clock", report.get("clock") or run.record.clock),
        ("seed", report.get("seed")),
        ("simulated", f"{run.record.duration_s:.1f} s, {run.record.samples} samples"),
        ("wall", f"{durations['wall_s']:.2f} s" + (f" ({speed:,.0f}× real time)" if speed
                                                   else "") if "wall_s" in durations else None),
        ("bus", (f"{bus.get('spec')}: {bus.get('frames_sent')} frames sent, "
                 f"{bus.get('frames_received')} received") if bus else None),
        ("bus log", run.bus_log.name if run.bus_log else None),
        ("scheduling", "; ".join(report.get("scheduling") or []) or None),
    ]))
    from hil.runner.realtime import GRANT_HINT, refused

    if refused(list(report.get("scheduling") or [])):
        body.append(f"<p class=\"note\">{_e('; '.join(refused(report['scheduling'])))}: the "
                    f"bench ran at normal priority; {_e(GRANT_HINT)}</p>")
    failures = report.get("controller_failures") or []
    # The check judges more than the loop recorded (nothing from a controller under the event
    # contract): what it says that the list does not, shown too.
    judged = next((c for c in checks if c["name"] == "controller.failures"
                   and c["outcome"] == "fail"), None)
    listed = {f["how"] for f in failures}
    more = [how for how in (judged["detail"].split("; ") if judged else [])
            if not any(how in known for known in listed)]
    if failures or more:
        body.append("<h2>controller failures</h2><ul>" + "".join(
            f"<li>t = {f['t_s']:.1f} s: {_e(f['how'])}</li>" for f in failures)
            + "".join(f"<li>{_e(how)}</li>" for how in more) + "</ul>")
    for note in run.notes:
        body.append(f"<p class=\"note\">{_e(note)}</p>")
    body.append("<h2>checks</h2>")
    body.append("<p>Stability is judged on the true plant force; <code>estimate.*</code> are the "
                "same figures on the controller's estimate, for information.</p>")
    body.append(checks_table(checks))
    for heading, text, data in images:
        body.append(f"<h2>{_e(heading)}</h2><p>{_e(text)}</p>{_img(data, heading)}")
    if report:
        command = (f"hil run --scenario {name} --controller {kind}"
                   + (f" --deadband {deadband:g}" if deadband else "")
                   + f" --seed {report.get('seed', 0)}"
                   + (" --realtime" if report.get("clock") == "realtime" else ""))
        body.append("<h2>again</h2>" + _rows([
            ("run it again", command),
            ("judge these files again", f"hil check {run.source}"),
            ("versions", ", ".join(f"{k} {v}" for k, v in report.get("versions", {}).items())),
        ]))
    return _page(title, body)


def _record_title(run: RecordedRun, verdict: str) -> str:
    report = run.report or {}
    name = (report.get("scenario") or {}).get("name") or run.source.name
    controller = report.get("controller") or {}
    deadband = controller.get("deadband_lbf")
    return (f"{name} · {controller.get('kind', 'bus')}"
            + (f" · ±{deadband:g} lbf" if deadband else "") + f" · {verdict}")


def write_run_report(source: str | Path, out: str | Path | None = None) -> Path:
    """Write the HTML report of a run folder (or a bus log) and return its path.

    See :func:`judge_and_write_run_report`.
    """
    return judge_and_write_run_report(source, out)[0]


def judge_and_write_run_report(
    source: str | Path, out: str | Path | None = None
) -> tuple[Path, Verdict]:
    """Judge a run folder (or a bus log) from its files, write its HTML report, and return the
    report's path and the verdict judged now (which is the one on the page, never the one
    stored in ``report.json``).

    Args:
        source: a run folder (``trace.csv``, ``report.json``, bus log) or a bus log.
        out: the file to write (default ``DIR/report.html``, or ``LOG.html`` for a log).

    Raises:
        PlotUnavailableError: without matplotlib.
        ConfigError: if ``source`` is no run folder or bus log.
    """
    if not have_matplotlib():
        raise PlotUnavailableError("reports need matplotlib: pip install 'vbs-hil[plot]'")
    source = Path(source)
    run = load(source)
    measurements, verdict = run.judge()
    verdict_text = verdict.value
    title = _record_title(run, verdict_text)
    images = [
        ("error against setpoint (the paper's Figs. 9-12)",
         "Force minus setpoint with the ±deadband: the true plant force (what the bench judges) "
         "and the controller's estimate (what the paper could plot); the setpoint beneath, "
         "then the valve states.", error_plot(run.record, title=title,
                                                measurements=measurements)),
        ("force traces",
         "Measured, true and estimated reaction force against the setpoint band; the air used "
         "from the cylinder; the controller's reply latency per sample.",
         force_plot(run.record, title=title, measurements=measurements)),
    ]
    page = run_report_html(run, measurements, verdict_text, images)
    if out is None:
        out = source / REPORT_HTML if source.is_dir() else source.with_suffix(".html")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(out)
    return out, verdict


def sweep_report_html(sweep: dict[str, Any], image: bytes) -> str:
    """The HTML page of a sweep: the paper's table and its figure."""
    from hil.runner.sweep import row_outcome

    title = f"vbs-hil sweep: {sweep.get('scenario', '')}"
    body = [f"<h1>{_e(title)}</h1>",
            f"<p>{_e(sweep.get('seeds'))} seed(s) per row, medians across seeds, judged on the "
            "true plant force"
            + (f"; {sweep['wall_s']:.1f} s wall" if sweep.get("wall_s") else "") + ".</p>"]
    head = ("<tr><th>controller</th><th>deadband</th><th>bench</th><th>paper</th>"
            "<th>limit-cycling runs</th><th>openings</th><th>max opens/min</th>"
            "<th>overshoot</th><th>RMS error</th><th>air / ideal</th></tr>")
    rows = []
    for r in sweep.get("rows", []):
        holds = row_outcome(r)
        paper = {True: "holds", False: "fails", None: "-"}[r.get("paper_holds")]
        agrees = {True: " ✓", False: " ✗", None: ""}[r.get("agrees_with_paper")]
        rows.append(
            f"<tr><td>{_e(r['controller'].upper())}</td><td>±{r['deadband_lbf']:g} lbf</td>"
            f"<td class=\"o-{_ROW_CLASS[r['holds']]}\">{_e(holds)}</td>"
            f"<td>{_e(paper + agrees)}</td>"
            f"<td class=\"num\">{r['limit_cycling_runs']}/{r['runs']}</td>"
            f"<td class=\"num\">{r['median_openings']:.0f}</td>"
            f"<td class=\"num\">{r['median_valves.max_opens_per_min']:.0f}</td>"
            f"<td class=\"num\">{r['median_stability.max_overshoot_lbf']:.2f} lbf</td>"
            f"<td class=\"num\">{r['median_stability.rms_error_lbf']:.2f} lbf</td>"
            f"<td class=\"num\">{r['median_gas.waste_ratio']:.1f}×</td></tr>")
    body.append("<h2>the paper's table</h2><table>" + head + "".join(rows) + "</table>")
    body.append("<h2>summary</h2>" + _img(image, "sweep summary"))
    cases = sweep.get("cases", [])
    failed = [c for c in cases if c.get("verdict") != "pass" and c.get("command")]
    if failed:
        # Each failed case with what was drawn for it, and the command that runs it again.
        body.append("<h2>cases that did not pass</h2><table><tr><th>controller</th>"
                    "<th>deadband</th><th>parameters</th><th>failed checks</th>"
                    "<th>run it again</th></tr>" + "".join(
                        f"<tr><td>{_e(c['controller'].upper())}</td>"
                        f"<td>±{c['deadband_lbf']:g}</td>"
                        f"<td>{_e(_parameters(c))}</td>"
                        f"<td>{_e(', '.join(c.get('failed', [])) or c.get('error') or '')}</td>"
                        f"<td><code>{_e(c['command'])}</code></td></tr>" for c in failed)
                    + "</table>")
    if cases:
        body.append("<h2>every run</h2><table><tr><th>controller</th><th>deadband</th>"
                    "<th>seed</th><th>verdict</th><th>failed checks</th></tr>" + "".join(
                        f"<tr><td>{_e(c['controller'].upper())}</td>"
                        f"<td>±{c['deadband_lbf']:g}</td><td>{c['seed']}</td>"
                        f"<td class=\"o-{_case_class(c['verdict'])}\">"
                        f"{_e(c['verdict'])}</td><td>{_e(', '.join(c.get('failed', [])))}</td>"
                        "</tr>" for c in cases) + "</table>")
    return _page(title, body)


#: A sweep row's cell class by its ``holds``: a row with a failed case fails (False); an
#: undetermined row (None: no failure, but a case the bench could not judge) is not a failure
#: and is not drawn as one.
_ROW_CLASS = {True: "pass", False: "fail", None: "undetermined"}



def _case_class(verdict: str) -> str:
    """A case's cell class: pass, fail, or undetermined (inconclusive, aborted, incomplete,
    error: the bench could not judge the controller)."""
    return verdict if verdict in ("pass", "fail") else "undetermined"


def _parameters(case: dict[str, Any]) -> str:
    drawn = sorted((case.get("parameters") or {}).items())
    return ", ".join(f"{k} = {v:.4g}" for k, v in drawn) or "nominal"


def write_sweep_report(sweep: dict[str, Any], out: str | Path) -> Path:
    """Write the HTML report of a sweep (``hil.runner.sweep.run_sweep``'s result).

    Raises:
        PlotUnavailableError: without matplotlib.
    """
    page = sweep_report_html(sweep, sweep_plot(sweep))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(out)  # whole or not at all, as the run's report
    return out
