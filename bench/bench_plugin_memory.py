"""Memory of a pytest session through the ``vbs_hil`` plugin: RSS growth over many ``hil_run``s.

Issue 12's target: memory flat in the number of runs a process makes, 200 runs through the
pytest plugin in one session growing at most 5 MB. This writes a throwaway test file of
``--runs`` tests, each one ``hil_run`` of the paper's scenario cut to ``--duration`` seconds
(fast clock, the KF stub, files kept in each test's tmp_path as the plugin does), and a
``conftest.py`` whose ``pytest_runtest_logfinish`` hook writes the session process's RSS after
every test. It runs that session in a child process (``python -m pytest``) and reports RSS after
``--warmup`` tests (imports, caches, the allocator's arenas), at the end, and the growth between.

With ``--baseline DIR`` (a source tree with ``hil`` and ``firmware_stub``, e.g. ``git archive
b911b49 hil firmware_stub fixtures | tar -x -C DIR``) each round runs a session on that tree too,
put first on ``PYTHONPATH``, beside the installed one: before and after side by side, in one
invocation on one machine state.

Usage: ``.venv/bin/python bench/bench_plugin_memory.py [--runs 200] [--duration 60]
[--baseline DIR] [--rounds 1]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

TEST_FILE = """
import pytest


@pytest.mark.parametrize("seed", range({runs}))
def test_run(hil_run, seed):
    result = hil_run("paper-step", controller="kf", deadband_lbf=2.5, seed=seed,
                     duration_s={duration})
    assert result.verdict.value in ("pass", "fail"), result.summary()
"""

CONFTEST = """
import os

_OUT = {out!r}


def pytest_runtest_logreport(report):
    # What pytest keeps of each test for JUnit: its user properties, on every report.
    if report.when == "call":
        size = sum(len(str(k)) + len(str(v)) for k, v in report.user_properties)
        with open(_OUT + ".props", "a") as handle:
            handle.write(f"{{len(report.user_properties)}} {{size}}\\n")


def pytest_runtest_logfinish(nodeid, location):
    with open("/proc/self/statm") as handle:
        pages = int(handle.read().split()[1])
    with open(_OUT, "a") as handle:
        handle.write(f"{{pages * os.sysconf('SC_PAGE_SIZE') / 1048576:.3f}}\\n")
"""


def session(runs: int, duration_s: float, warmup: int, source: Path | None = None) -> dict:
    """One pytest session of ``runs`` hil_run tests; RSS after each test, MB. ``source``: a
    tree whose ``hil`` is imported instead of the installed one."""
    env = dict(os.environ)
    if source is not None:
        env["PYTHONPATH"] = os.pathsep.join(
            [str(source), *filter(None, [env.get("PYTHONPATH")])])
    with tempfile.TemporaryDirectory(prefix="bench-plugin-") as tmp:
        folder = Path(tmp)
        rss_file = folder / "rss.txt"
        (folder / "test_many_runs.py").write_text(
            textwrap.dedent(TEST_FILE.format(runs=runs, duration=duration_s)))
        (folder / "conftest.py").write_text(textwrap.dedent(CONFTEST.format(out=str(rss_file))))
        done = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-p", "no:randomly", "-p", "no:cacheprovider",
             "--basetemp", str(folder / "base"), str(folder / "test_many_runs.py")],
            cwd=folder, capture_output=True, text=True, env=env)
        rss = [float(line) for line in rss_file.read_text().split()] if rss_file.exists() else []
        props_file = Path(str(rss_file) + ".props")
        props = ([tuple(map(int, line.split())) for line in props_file.read_text().splitlines()]
                 if props_file.exists() else [(0, 0)])
    if done.returncode != 0 or len(rss) != runs:
        raise SystemExit(f"the session failed (exit {done.returncode}, {len(rss)} of {runs} "
                         f"tests):\n{done.stdout[-3000:]}\n{done.stderr[-2000:]}")
    after_warmup = rss[warmup - 1]
    return {"source": str(source) if source else "installed", "runs": runs,
            "duration_s": duration_s, "warmup": warmup,
            "rss_after_warmup_mb": after_warmup, "rss_end_mb": rss[-1],
            "rss_max_mb": max(rss), "growth_mb": rss[-1] - after_warmup,
            "growth_max_mb": max(rss[warmup:]) - after_warmup if runs > warmup else 0.0,
            # Growth that levels off (the allocator's arenas filling) is not growth per run: the
            # second half of the session says which it is.
            "growth_first_half_mb": rss[(warmup + runs) // 2 - 1] - after_warmup,
            "growth_second_half_mb": rss[-1] - rss[(warmup + runs) // 2 - 1],
            "junit_properties_per_test": max(n for n, _ in props),
            "junit_property_bytes_per_test": max(b for _, b in props)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--duration", type=float, default=70.0,
                        help="simulated seconds of each run (default 70: past paper-step's "
                        "first step, so that a run can pass)")
    parser.add_argument("--warmup", type=int, default=10)
    parser.add_argument("--baseline", type=Path, default=None, metavar="DIR",
                        help="also run each round on this source tree (before vs after)")
    parser.add_argument("--rounds", type=int, default=1,
                        help="sessions of each tree, interleaved (default 1)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args()
    if not 0 < args.warmup < args.runs:
        parser.error("expected 0 < --warmup < --runs")
    if args.baseline is not None and not (args.baseline / "hil" / "__init__.py").is_file():
        parser.error(f"--baseline {args.baseline}: expected a tree with hil/__init__.py")
    from machine import describe

    sources = [args.baseline, None] if args.baseline is not None else [None]
    results = [session(args.runs, args.duration, args.warmup, source)
               for _ in range(args.rounds) for source in sources]
    if args.json:
        print(json.dumps({"machine": describe(), "sessions": results}, indent=2))
        return 0
    print(describe())
    for figures in results:
        print(f"{figures['source']}: {figures['runs']} hil_run tests of "
              f"{figures['duration_s']:g} s simulated in one pytest session: RSS "
              f"{figures['rss_after_warmup_mb']:.1f} MB after {figures['warmup']}, "
              f"{figures['rss_end_mb']:.1f} MB at the end (max {figures['rss_max_mb']:.1f}): "
              f"growth {figures['growth_mb']:+.2f} MB (first half "
              f"{figures['growth_first_half_mb']:+.2f}, second half "
              f"{figures['growth_second_half_mb']:+.2f}) "
              f"(target <= 5 MB: {'met' if figures['growth_mb'] <= 5 else 'NOT met'}); "
              f"JUnit properties a test: {figures['junit_properties_per_test']}, "
              f"{figures['junit_property_bytes_per_test'] / 1000:.1f} kB of text")
    return 0


if __name__ == "__main__":
    sys.exit(main())
