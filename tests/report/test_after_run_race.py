"""Two background drawers of report.html in one folder (two fast runs one after the other into
the same --out): each draws into a scratch file of its own and puts its page in place under
the folder's lock, so neither deletes nor renames the other's page, and the page left is the
last run's."""

from __future__ import annotations

import json
import subprocess
import sys
import threading

import pytest

import hil.report.html as html
from hil.report import have_matplotlib
from hil.report.after_run import draw, report_digest
from hil.runner.run import RunOptions, run_bench

pytestmark = pytest.mark.skipif(not have_matplotlib(), reason="reports need matplotlib")


def _run(out, seed):
    run_bench(RunOptions(controller="kf", deadband_lbf=2.5, duration_s=10, seed=seed,
                         out_dir=out))


def _scratch(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith(".report.html"))


def test_a_stale_drawer_neither_deletes_nor_places_the_next_runs_page(tmp_path, monkeypatch):
    out = tmp_path / "run"
    _run(out, 1)
    first = report_digest(out)
    real = html.judge_and_write_run_report
    drawn = {"a": threading.Event(), "b": threading.Event()}
    go = {"a": threading.Event(), "b": threading.Event()}
    rendering = threading.Lock()  # matplotlib draws one page at a time in one process

    def paused(source, target=None):
        me = threading.current_thread().name
        with rendering:
            result = real(source, target)
        drawn[me].set()
        assert go[me].wait(60)
        return result

    monkeypatch.setattr(html, "judge_and_write_run_report", paused)
    results = {}

    def drawer(name, digest):
        try:
            results[name] = draw(out, digest)
        except Exception as error:  # the old shared scratch name: B's page was deleted
            results[name] = error

    a = threading.Thread(target=drawer, args=("a", first), name="a")
    a.start()
    assert drawn["a"].wait(60)  # A has drawn run 1's page and not yet put it in place
    _run(out, 2)  # run 2 into the same folder while A is still at it
    second = report_digest(out)
    assert second != first
    b = threading.Thread(target=drawer, args=("b", second), name="b")
    b.start()
    assert drawn["b"].wait(60)
    go["a"].set()  # A finds its report gone and gives up: with B's page left alone
    a.join(60)
    go["b"].set()
    b.join(60)
    assert results == {"a": False, "b": True}
    verdict = json.loads((out / "report.json").read_text())["verdict"]
    page = (out / "report.html").read_text(encoding="utf-8")
    assert f'class="verdict {verdict}"' in page
    assert "--seed 2" in page and "--seed 1" not in page  # run 2's page, not run 1's
    assert _scratch(out) == []


def test_two_drawers_started_together_leave_one_whole_page_and_no_scratch(tmp_path):
    out = tmp_path / "run"
    _run(out, 3)
    digest = report_digest(out)
    drawers = [subprocess.Popen([sys.executable, "-m", "hil.report.after_run", str(out), digest],
                                stderr=subprocess.PIPE, text=True) for _ in range(2)]
    errors = [p.communicate(timeout=180)[1] for p in drawers]
    assert [p.returncode for p in drawers] == [0, 0], errors
    assert (out / "report.html").stat().st_size > 50_000
    assert _scratch(out) == []
