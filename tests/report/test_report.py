"""Plots are PNG images of the promised size; the HTML reports embed them and reach for nothing
on the network."""

from __future__ import annotations

import base64
import json
import re
import zlib

import pytest

from hil.cli import main
from hil.recorded import load
from hil.report import write_run_report, write_sweep_report
from hil.report.plots import SIZE, error_plot, force_plot, png_size, sweep_plot
from hil.runner.run import RunOptions, run_bench
from hil.runner.sweep import run_sweep

pytest.importorskip("matplotlib")

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _check_png(data: bytes) -> None:
    """A whole PNG: signature, IHDR of the figure's size, chunks with good CRCs, IEND last."""
    assert data[:8] == PNG_MAGIC
    assert png_size(data) == SIZE
    pos, kinds = 8, []
    while pos < len(data):
        length = int.from_bytes(data[pos:pos + 4], "big")
        kind = data[pos + 4:pos + 8]
        body = data[pos + 8:pos + 8 + length]
        crc = int.from_bytes(data[pos + 8 + length:pos + 12 + length], "big")
        assert zlib.crc32(kind + body) == crc, kind
        kinds.append(kind)
        pos += 12 + length
    assert kinds[0] == b"IHDR" and kinds[-1] == b"IEND" and b"IDAT" in kinds


def _images(page: str) -> list[bytes]:
    sources = re.findall(r'<img src="([^"]*)"', page)
    assert sources and all(s.startswith("data:image/png;base64,") for s in sources)
    return [base64.b64decode(s.split(",", 1)[1], validate=True) for s in sources]


def _offline(page: str) -> None:
    assert not re.search(r"https?://", page, re.IGNORECASE)
    assert "<script" not in page.lower() and "<link" not in page.lower()
    assert "@import" not in page and "url(" not in page
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "run"
    run_bench(RunOptions(controller="ma", deadband_lbf=2.5, duration_s=120, seed=2,
                         out_dir=out))
    return out


def test_hil_report_writes_one_offline_page_with_the_checks_and_both_plots(run_folder, capsys):
    stored = json.loads((run_folder / "report.json").read_text())["verdict"]
    # The exit code is the verdict's, judged again from the files (MA at ±2.5 fails).
    assert main(["report", str(run_folder)]) == {"pass": 0, "fail": 1}[stored]
    printed = capsys.readouterr().out
    assert f"report: {run_folder}/report.html" in printed
    assert f"verdict: {stored}" in printed
    page = (run_folder / "report.html").read_text(encoding="utf-8")
    _offline(page)
    images = _images(page)
    assert len(images) == 2
    for data in images:
        _check_png(data)
    report = json.loads((run_folder / "report.json").read_text())
    for check in report["checks"]:
        assert f"<code>{check['name']}</code>" in page
    assert f'class="verdict {report["verdict"]}"' in page
    assert "error against setpoint (the paper&#x27;s Figs. 9-12)" in page
    assert f"hil check {run_folder}" in page


def test_plots_of_a_record_without_true_force_still_draw(run_folder):
    bus_only = load(run_folder / "bus.blf").record
    for plot in (error_plot, force_plot):
        _check_png(plot(bus_only, title="from the bus"))
    page_path = write_run_report(run_folder / "bus.blf", run_folder / "bus.html")
    page = page_path.read_text(encoding="utf-8")
    _offline(page)
    assert len(_images(page)) == 2
    assert "only a bus log" in page


def test_sweep_summary_plot_and_page(tmp_path):
    sweep = run_sweep(["ma", "kf"], [5.0, 1.25], 1, duration_s=60, workers=1)
    _check_png(sweep_plot(sweep))
    page = write_sweep_report(sweep, tmp_path / "sweep.html").read_text(encoding="utf-8")
    _offline(page)
    images = _images(page)
    assert len(images) == 1
    _check_png(images[0])
    for row in sweep["rows"]:
        assert f"±{row['deadband_lbf']:g} lbf" in page
    assert page.count("<tr>") >= 1 + len(sweep["rows"]) + 1 + len(sweep["cases"])


def test_hil_sweep_html_option_and_report_of_its_json(tmp_path, capsys):
    html, js = tmp_path / "s.html", tmp_path / "s.json"
    code = main(["sweep", "--controller", "kf", "--deadband", "2.5", "--seeds", "1",
                 "--duration", "70", "--workers", "1", "--json", str(js), "--html", str(html)])
    assert code in (0, 1)
    _offline(html.read_text(encoding="utf-8"))
    assert main(["report", str(js), "--out", str(tmp_path / "again.html")]) == 0
    assert len(_images((tmp_path / "again.html").read_text(encoding="utf-8"))) == 1
    capsys.readouterr()
