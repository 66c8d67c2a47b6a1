"""``report.html`` drawn after ``hil run`` has returned, by a process of its own.

Drawing the two plots costs a fast run twice the run itself (matplotlib's import and rendering);
the verdict, ``report.json``, ``trace.csv`` and the bus log are complete without it. So a fast
``hil run`` starts ``python -m hil.report.background DIR DIGEST`` and exits: that process judges
the folder from its files, as ``hil report DIR`` does, and puts ``report.html`` in place only if
``report.json`` is still the one it was started for (``DIGEST``, its SHA-256): a later run into
the same folder must never be shown the page of an earlier one. The page appears whole or not at
all (written beside it, then renamed).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import subprocess
import sys
from pathlib import Path

from hil.runner.recorder import HTML_NAME

#: What the drawing process writes before the page is known to be this run's.
DRAWING_NAME = ".report.html.drawing"


def report_digest(out_dir: Path) -> str | None:
    """The SHA-256 of ``DIR/report.json``, None if it cannot be read."""
    try:
        return hashlib.sha256((Path(out_dir) / "report.json").read_bytes()).hexdigest()
    except OSError:
        return None


def start(out_dir: str | Path) -> bool:
    """Start drawing ``DIR/report.html`` in a detached process; False if it could not start."""
    digest = report_digest(Path(out_dir))
    if digest is None:
        return False
    try:
        subprocess.Popen(
            [sys.executable, "-m", "hil.report.background", str(out_dir), digest],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True,  # a Ctrl-C in the terminal after the run leaves it be
        )
    except OSError:
        return False
    return True


def draw(out_dir: Path, digest: str) -> bool:
    """Judge ``out_dir`` from its files and put its ``report.html`` in place if ``report.json``
    is still the one of ``digest``; True if it did."""
    from hil.report.html import judge_and_write_run_report

    drawing = out_dir / DRAWING_NAME
    try:
        if report_digest(out_dir) != digest:
            return False
        judge_and_write_run_report(out_dir, drawing)
        if report_digest(out_dir) != digest:  # another run started here meanwhile
            return False
        drawing.replace(out_dir / HTML_NAME)
        return True
    finally:
        for leftover in (drawing, drawing.with_name(drawing.name + ".tmp")):
            with contextlib.suppress(OSError):
                leftover.unlink()


def main(argv: list[str]) -> int:
    out_dir, digest = Path(argv[0]), argv[1]
    with contextlib.suppress(OSError, AttributeError):
        os.nice(10)  # after the run: out of the way of whatever the user runs next
    return 0 if draw(out_dir, digest) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
