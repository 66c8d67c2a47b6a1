"""The report's figures as PNG bytes, drawn with matplotlib's Agg canvas (no display, no pyplot).

Every figure is :data:`SIZE` pixels (``FIGSIZE`` inches at ``DPI``), never cropped to its
content, so a report always has the same layout. Figures are built on
:class:`matplotlib.figure.Figure` directly rather than through pyplot: nothing global is touched,
so plotting is safe on any thread and leaves no figures open.
"""

from __future__ import annotations

import importlib.util
import io
from collections.abc import Sequence
from typing import Any

import numpy as np

from hil.checks import Measurement, Outcome, RunRecord
from hil.errors import HilError

DPI = 100
FIGSIZE = (12.0, 7.5)
#: Width and height in pixels of every figure.
SIZE = (int(FIGSIZE[0] * DPI), int(FIGSIZE[1] * DPI))

TRUE, ESTIMATE, MEASURED, SETPOINT = "#1a9850", "#2166ac", "#9e9e9e", "black"
FILL, VENT = "#1a9850", "#d73027"
FAULT, FAILED = "#762a83", "#d73027"
#: The zoomed error panel spans this many deadbands either side of the setpoint.
ZOOM_DEADBANDS = 3.0
#: A valve opening is drawn at least this fraction of the run wide, so that a 0.1 s opening in
#: a long run is more than a fraction of a pixel.
MIN_OPENING_FRACTION = 1.0 / 600.0


class PlotUnavailableError(HilError):
    """matplotlib is not installed (it is the optional ``plot`` extra)."""


def have_matplotlib() -> bool:
    """Whether matplotlib can be imported here."""
    return importlib.util.find_spec("matplotlib") is not None


def _figure(nrows: int, height_ratios: list[float], *, sharex: bool = True) -> tuple[Any, Any]:
    if not have_matplotlib():
        raise PlotUnavailableError("plots need matplotlib: pip install 'vbs-hil[plot]'")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, 1, sharex=sharex, height_ratios=height_ratios, squeeze=False)
    return fig, axes[:, 0]


def png(fig: Any) -> bytes:
    """The figure as PNG bytes, exactly :data:`SIZE` pixels."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI, metadata={"Software": None})
    return buffer.getvalue()


def _openings(t: np.ndarray, state: np.ndarray, end_s: float) -> list[tuple[float, float]]:
    """``(start, width)`` of each run of samples with ``state`` set, at least
    :data:`MIN_OPENING_FRACTION` of the run wide."""
    if not state.any():
        return []
    edges = np.diff(np.concatenate(([0], state.astype(np.int8), [0])))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    nxt = np.append(t[1:], end_s)
    least = (end_s - float(t[0])) * MIN_OPENING_FRACTION
    return [(float(t[a]), max(float(nxt[b - 1] - t[a]), least))
            for a, b in zip(starts, stops, strict=True)]


def _valves(ax: Any, record: RunRecord) -> None:
    t = record.t_s
    if t.size:
        ax.broken_barh(_openings(t, record.fill, record.duration_s), (1.1, 0.8), color=FILL,
                       lw=0)
        ax.broken_barh(_openings(t, record.vent, record.duration_s), (0.1, 0.8), color=VENT,
                       lw=0)
        # What the valves did where it differs from the command (a valve fault).
        for effective, lo in ((record.fill_effective, 1.1), (record.vent_effective, 0.1)):
            commanded = record.fill if lo > 1 else record.vent
            off = np.isfinite(effective) & ((effective > 0) != commanded)
            if off.any():
                ax.broken_barh(_openings(t, off, record.duration_s), (lo + 0.3, 0.2),
                               color=FAULT, lw=0)
    fill_opens = int(np.count_nonzero(np.diff(record.fill.astype(int)) > 0) + record.fill[:1].sum())
    vent_opens = int(np.count_nonzero(np.diff(record.vent.astype(int)) > 0) + record.vent[:1].sum())
    ax.set_yticks([0.5, 1.5], [f"vent ({vent_opens})", f"fill ({fill_opens})"])
    ax.set_ylim(0, 2)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("valves\n(openings)")
    ax.grid(axis="x", alpha=0.3)


def _has(values: np.ndarray) -> bool:
    return bool(values.size) and not np.all(np.isnan(values))


def _faults(axes: Sequence[Any], record: RunRecord) -> None:
    """Shade every fault window on every axis; name it on the second (the first has the
    legend)."""
    for i, w in enumerate(record.faults):
        end = record.duration_s if w.end_s is None else w.end_s
        for ax in axes:
            ax.axvspan(w.start_s, end, color=FAULT, alpha=0.12, lw=0)
        axes[1].annotate(w.kind, (w.start_s, 1.0), xycoords=("data", "axes fraction"),
                         xytext=(2, -10 - 9 * (i % 3)), textcoords="offset points",
                         fontsize=8, color=FAULT)


def _failed_checks(axes: Sequence[Any], measurements: Sequence[Measurement]) -> None:
    """A dotted line at the time of every failed check, named on the first axis."""
    for i, m in enumerate(x for x in measurements
                          if x.outcome is Outcome.FAIL and x.at_s is not None):
        for ax in axes:
            ax.axvline(m.at_s, color=FAILED, ls=":", lw=1.0)
        axes[0].annotate(f"✗ {m.name}", (m.at_s, 0.0), xycoords=("data", "axes fraction"),
                         xytext=(2, 4 + 9 * (i % 4)), textcoords="offset points", fontsize=8,
                         color=FAILED)


def _error_traces(ax: Any, record: RunRecord, *, labels: bool) -> None:
    t = record.t_s
    band = record.deadband_lbf
    ax.fill_between(t, -band, band, step="post", color="#fee08b", alpha=0.5, lw=0,
                    label="± deadband" if labels else None)
    ax.step(t, band, where="post", color="black", ls="--", lw=0.9)
    ax.step(t, -band, where="post", color="black", ls="--", lw=0.9)
    ax.axhline(0.0, color="black", lw=0.5, alpha=0.5)
    if _has(record.estimate_lbf):
        ax.plot(t, record.estimate_lbf - record.setpoint_lbf, color=ESTIMATE, lw=1.0,
                label="estimate − setpoint (the paper's error)" if labels else None)
    if _has(record.force_true_lbf):
        ax.plot(t, record.force_true_lbf - record.setpoint_lbf, color=TRUE, lw=1.3,
                label="true force − setpoint (judged)" if labels else None)
    ax.grid(alpha=0.3)


def error_plot(record: RunRecord, *, title: str = "",
               measurements: Sequence[Measurement] = ()) -> bytes:
    """The paper's Figs. 9-12: error = force − setpoint against time with the ±deadband (true
    force and the controller's estimate), the same zoomed to ±3 deadbands (so that a narrow
    band is more than a strip), the setpoint beneath and the valve states at the bottom
    (commanded; where a fault made a valve do otherwise, a bar in the middle says so). Fault
    windows are shaded, and every failed check of ``measurements`` is marked at its time."""
    fig, (ax, ax_zoom, ax_sp, ax_v) = _figure(4, [2.4, 2.0, 1.0, 0.9])
    t = record.t_s
    _error_traces(ax, record, labels=True)
    if not _has(record.force_true_lbf):
        ax.text(0.01, 0.03, "no true force in this record (seen from the bus)",
                transform=ax.transAxes, color="#b35806")
    ax.set_ylabel("error (lbf)")
    ax.legend(loc="upper right", fontsize=9, ncols=3)
    ax.set_title(title or "error against setpoint (Figs. 9-12)")
    _error_traces(ax_zoom, record, labels=False)
    widest = float(np.nanmax(record.deadband_lbf)) if _has(record.deadband_lbf) else 1.0
    ax_zoom.set_ylim(-ZOOM_DEADBANDS * widest, ZOOM_DEADBANDS * widest)
    ax_zoom.set_ylabel(f"error, ±{ZOOM_DEADBANDS:g} deadbands\n(lbf)")
    ax_sp.step(t, record.setpoint_lbf, where="post", color=SETPOINT, lw=1.2)
    ax_sp.set_ylabel("setpoint (lbf)")
    ax_sp.grid(alpha=0.3)
    _valves(ax_v, record)
    axes = (ax, ax_zoom, ax_sp, ax_v)
    _faults(axes, record)
    _failed_checks(axes, measurements)
    if t.size:
        ax_v.set_xlim(t[0], record.duration_s)
    return png(fig)


def force_plot(record: RunRecord, *, title: str = "",
               measurements: Sequence[Measurement] = ()) -> bytes:
    """Forces against the setpoint band (measured, true, estimate), the air used and the
    controller's reply latency; fault windows shaded, failed checks marked."""
    fig, (ax, ax_gas, ax_lat) = _figure(3, [3.0, 1.2, 1.2])
    t = record.t_s
    sp, band = record.setpoint_lbf, record.deadband_lbf
    ax.fill_between(t, sp - band, sp + band, step="post", color="#fee08b", alpha=0.6, lw=0,
                    label="setpoint ± deadband")
    ax.step(t, sp, where="post", color=SETPOINT, lw=0.8, label="setpoint")
    if _has(record.force_measured_lbf):
        ax.plot(t, record.force_measured_lbf, color=MEASURED, lw=0.5, alpha=0.8,
                label="measured (load cell)")
    if _has(record.estimate_lbf):
        ax.plot(t, record.estimate_lbf, color=ESTIMATE, lw=1.0, label="estimate")
    if _has(record.force_true_lbf):
        ax.plot(t, record.force_true_lbf, color=TRUE, lw=1.3, label="true")
    off = record.off_bottom
    if off.any():
        ax.fill_between(t, 0, 1, where=off, transform=ax.get_xaxis_transform(), color=VENT,
                        alpha=0.2, lw=0, label="off the bottom")
    ax.set_ylabel("reaction force (lbf)")
    ax.legend(loc="upper right", fontsize=9, ncols=3)
    ax.grid(alpha=0.3)
    ax.set_title(title or "force traces")
    used_g = (record.initial_cylinder_air_kg - record.cylinder_air_kg) * 1e3
    if _has(used_g):
        ax_gas.plot(t, used_g, color="#762a83", lw=1.2)
        ax_gas.set_ylabel("air used (g)")
    else:
        ax_gas.text(0.01, 0.4, "no gas figures in this record (seen from the bus)",
                    transform=ax_gas.transAxes, color="#b35806")
        ax_gas.set_yticks([])
    ax_gas.grid(alpha=0.3)
    latency_ms = record.latency_s * 1e3
    if _has(latency_ms):
        ax_lat.plot(t, latency_ms, ".", ms=1.5, color="#35978f")
        missed = np.isnan(latency_ms)
        if missed.any():
            top = float(np.nanmax(latency_ms))
            ax_lat.plot(t[missed], np.full(missed.sum(), top), "x", color=VENT, ms=4,
                        label="missed reply")
            ax_lat.legend(loc="upper right", fontsize=8)
    ax_lat.ticklabel_format(axis="y", style="plain", useOffset=False)
    ax_lat.set_ylim(bottom=0)
    ax_lat.set_ylabel("reply latency (ms)")
    ax_lat.set_xlabel("time (s)")
    ax_lat.grid(alpha=0.3)
    axes = (ax, ax_gas, ax_lat)
    _faults(axes, record)
    _failed_checks(axes, measurements)
    if t.size:
        ax_lat.set_xlim(t[0], record.duration_s)
    return png(fig)


#: The sweep figure's panels: (median key in a row, case key, axis label, limit line).
SWEEP_PANELS = (
    ("median_openings", "openings", "valve openings", None),
    ("median_stability.max_overshoot_lbf", "stability.max_overshoot_lbf",
     "max overshoot (lbf)", 1.0),
    ("median_stability.rms_error_lbf", "stability.rms_error_lbf", "RMS error (lbf)", None),
    ("median_gas.waste_ratio", "gas.waste_ratio", "air used / ideal", 2.0),
)


#: How a sweep row's bar is drawn by what the bench found: ``holds`` True (every case passed),
#: False (a case failed, whatever the others) or None (undetermined: no case failed but one is in
#: error, inconclusive, aborted or incomplete, so the bench could not judge the row; never drawn
#: as a failure).
ROW_STYLES = {
    True: {"hatch": None, "alpha": 0.85, "mark": None},
    False: {"hatch": "//", "alpha": 0.85, "mark": None},
    None: {"hatch": "..", "alpha": 0.3, "mark": "?"},
}
#: A row's state by its ``holds``, as the bar's ``gid`` carries it (``ma:2.5:undetermined``).
ROW_STATES = {True: "holds", False: "fails", None: "undetermined"}


def sweep_plot(sweep: dict[str, Any], *, title: str = "") -> bytes:
    """The paper's comparison: per deadband, each controller's medians as bars and every seed
    as a dot; hatched bars failed on the bench, faded dotted ones marked ? could not be judged
    there, ✓/✗ says whether the bench's verdict matches the paper."""
    return png(sweep_figure(sweep, title=title))


def sweep_figure(sweep: dict[str, Any], *, title: str = "") -> Any:
    """:func:`sweep_plot`'s figure (a matplotlib Figure); each bar's ``gid`` is
    ``controller:deadband:state`` with the state from :data:`ROW_STATES`."""
    if not have_matplotlib():
        raise PlotUnavailableError("plots need matplotlib: pip install 'vbs-hil[plot]'")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2).ravel()
    rows = sweep.get("rows", [])
    cases = sweep.get("cases", [])
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    deadbands = sorted({float(r["deadband_lbf"]) for r in rows}, reverse=True)
    colours = {"ma": "#e08214", "kf": "#2166ac"}
    width = 0.8 / max(len(controllers), 1)
    x = np.arange(len(deadbands))
    for ax, (median_key, case_key, label, limit) in zip(axes, SWEEP_PANELS, strict=True):
        for i, controller in enumerate(controllers):
            offset = (i - (len(controllers) - 1) / 2) * width
            for j, deadband in enumerate(deadbands):
                row = next((r for r in rows if r["controller"] == controller
                            and float(r["deadband_lbf"]) == deadband), None)
                if row is None:
                    continue
                value = row.get(median_key)
                value = np.nan if value is None else float(value)
                style = ROW_STYLES[row["holds"]]
                ax.bar(x[j] + offset, value, width * 0.9,
                       color=colours.get(controller, f"C{i}"), alpha=style["alpha"],
                       hatch=style["hatch"], edgecolor="white",
                       label=controller.upper() if j == 0 else None,
                       gid=f"{controller}:{deadband:g}:{ROW_STATES[row['holds']]}")
                seeds = [float(c[case_key]) for c in cases
                         if c["controller"] == controller
                         and float(c["deadband_lbf"]) == deadband
                         and c.get(case_key) is not None]
                ax.plot(np.full(len(seeds), x[j] + offset), seeds, "o", ms=3, color="black",
                        alpha=0.6)
                agrees = row.get("agrees_with_paper")
                top = max([v for v in (value, *seeds) if np.isfinite(v)], default=0.0)
                if style["mark"]:
                    ax.annotate(style["mark"], (x[j] + offset, top), xytext=(0, 3),
                                textcoords="offset points", ha="center", color="#777",
                                fontsize=11)
                elif agrees is not None and np.isfinite(value):
                    ax.annotate("✓" if agrees else "✗", (x[j] + offset, top),
                                xytext=(0, 3), textcoords="offset points", ha="center",
                                color="#1a9850" if agrees else "#d73027", fontsize=11)
        if limit is not None:
            ax.axhline(limit, color="#d73027", ls="--", lw=0.9, label=f"limit {limit:g}")
        ax.set_xticks(x, [f"±{d:g}" for d in deadbands])
        ax.set_xlabel("deadband (lbf)")
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
        ax.margins(y=0.15)
    axes[0].legend(fontsize=9)
    fig.suptitle(title or (f"{sweep.get('scenario', 'sweep')}: medians of {sweep.get('seeds')} "
                           "seed(s) (dots: each seed; hatched: fails on the bench; "
                           "faded, ?: undetermined; ✓/✗: agrees with the paper)"), fontsize=11)
    return fig


def png_size(data: bytes) -> tuple[int, int]:
    """Width and height from a PNG's IHDR chunk.

    Raises:
        ValueError: if ``data`` is not a PNG.
    """
    if data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
        raise ValueError("not a PNG image")
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
