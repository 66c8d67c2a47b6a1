"""report.html after a fast ``hil run``: drawn by a process of its own, never another run's page."""

from __future__ import annotations

import json
import time

import pytest

from hil.cli import main
from hil.report import have_matplotlib
from hil.report.after_run import DRAWING_PREFIX, draw, report_digest
from hil.runner.run import RunOptions, run_bench
from tests.judged import QUICK_STEP

pytestmark = pytest.mark.skipif(not have_matplotlib(), reason="reports need matplotlib")


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("background") / "run"
    run_bench(RunOptions(controller="kf", deadband_lbf=2.5, duration_s=20, seed=3, out_dir=out))
    return out


def test_the_page_is_put_in_place_for_the_report_it_was_started_for(run_folder):
    digest = report_digest(run_folder)
    assert draw(run_folder, digest)
    page = (run_folder / "report.html").read_text(encoding="utf-8")
    verdict = json.loads((run_folder / "report.json").read_text())["verdict"]
    assert f'class="verdict {verdict}"' in page
    assert not [p for p in run_folder.iterdir() if p.name.startswith(DRAWING_PREFIX)]


def test_a_folder_whose_report_changed_meanwhile_gets_no_page(run_folder):
    digest = report_digest(run_folder)
    (run_folder / "report.html").unlink(missing_ok=True)
    report = json.loads((run_folder / "report.json").read_text())
    report["created"] = "a moment later"  # another run into the same folder
    (run_folder / "report.json").write_text(json.dumps(report))
    assert not draw(run_folder, digest)
    assert not (run_folder / "report.html").exists()
    assert not [p for p in run_folder.iterdir() if p.name.startswith(DRAWING_PREFIX)]


def test_a_fast_hil_run_returns_before_its_page_which_comes_after(tmp_path, capsys):
    out = tmp_path / "run"
    # A step that judges the controller (record.longest_judged_hold_s); this is about the page.
    code = main(["run", "--scenario", str(QUICK_STEP), "--no-dashboard", "--out", str(out)])
    printed = capsys.readouterr().out.replace("\n", "")
    assert code == 0
    assert f"report: {out}/report.html (being drawn in the background" in printed
    deadline = time.monotonic() + 120  # a loaded machine; it takes about a second
    while not (out / "report.html").exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert (out / "report.html").stat().st_size > 50_000


def test_html_wait_draws_it_before_returning_and_off_not_at_all(tmp_path, capsys):
    # A step that judges the controller (record.longest_judged_hold_s); this is about the page.
    short = ["--scenario", str(QUICK_STEP)]
    assert main(["run", *short, "--no-dashboard", "--html", "wait",
                 "--out", str(tmp_path / "wait")]) == 0
    assert (tmp_path / "wait" / "report.html").exists()
    assert main(["run", *short, "--no-dashboard", "--html", "off",
                 "--out", str(tmp_path / "off")]) == 0
    assert not (tmp_path / "off" / "report.html").exists()
    assert "report:" not in capsys.readouterr().out.split("files:")[-1]
