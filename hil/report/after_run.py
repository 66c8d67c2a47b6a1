"""``hil run``'s last step: ``report.html``, drawn before it returns or by a process of its own.

:func:`report_after_run` draws it at once, or (``background=True``, what a fast run does) starts
``python -m hil.report.after_run DIR DIGEST`` and returns. Drawing the two plots costs a fast
run twice the run itself (matplotlib's import and rendering), and the verdict, ``report.json``,
``trace.csv`` and the bus log are complete without them. That process judges the folder from its
files, as ``hil report DIR`` does, and puts ``report.html`` in place only if ``report.json`` is
still the one it was started for (``DIGEST``, its SHA-256): a later run into the same folder must
never be shown the page of an earlier one. The page appears whole or not at all: each drawer
writes a scratch file of its own (:func:`scratch_path`: two fast runs one after the other into
one folder start two drawers, which must never delete or rename each other's page) and renames
it over ``report.html`` holding the folder's lock, checking ``report.json`` before and after.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import secrets
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from hil.runner.recorder import HTML_NAME

#: The start of a drawer's scratch file's name (the page before it is known to be this run's).
DRAWING_PREFIX = ".report.html."


def scratch_path(out_dir: Path) -> Path:
    """A scratch file for one drawer's page, unique to it (process and a random token)."""
    return out_dir / f"{DRAWING_PREFIX}{os.getpid()}-{secrets.token_hex(4)}.drawing"


@contextlib.contextmanager
def _folder_lock(out_dir: Path) -> Iterator[None]:
    """The folder's own descriptor locked (``flock``): one drawer at a time checks the report
    and puts its page in place. The kernel drops it if a drawer dies; no lock file is left."""
    from filelock import lock_descriptor, unlock_descriptor

    try:
        fd = os.open(out_dir, os.O_RDONLY)
    except OSError:  # a system whose folders cannot be opened (Windows): unlocked
        yield
        return
    try:
        locked = False
        with contextlib.suppress(OSError):
            locked = lock_descriptor(fd)
        try:
            yield
        finally:
            if locked:
                with contextlib.suppress(OSError):
                    unlock_descriptor(fd)
    finally:
        os.close(fd)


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
            [sys.executable, "-m", "hil.report.after_run", str(out_dir), digest],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True,  # a Ctrl-C in the terminal after the run leaves it be
        )
    except OSError:
        return False
    return True


def report_after_run(
    out_dir: str | Path | None, console: Any = None, *, background: bool = False
) -> Path | None:
    """``hil run``'s last step: write ``DIR/report.html`` if matplotlib is there.

    ``background``: start a process that draws it and return at once, without waiting for the
    page (nor importing matplotlib or the report's modules here).

    Never raises: a report that cannot be drawn is said, not fatal to the run's exit code.
    """
    from hil.report.plots import have_matplotlib

    # Plain text: rich markup would take "[plot]" in the hint below for a tag and drop it.
    say = (lambda text: console.print(text, markup=False, highlight=False)) \
        if console is not None else print
    if out_dir is None or not (Path(out_dir) / "trace.csv").exists():
        return None
    if not have_matplotlib():
        say("report.html not written: plots need matplotlib (pip install 'vbs-hil[plot]'); "
            f"later: hil report {out_dir}")
        return None
    path = Path(out_dir) / HTML_NAME
    if background and start(out_dir):
        say(f"report: {path} (being drawn in the background, ready in a second or two; "
            f"or now: hil report {out_dir})")
        return path
    from hil.report.html import write_run_report

    try:
        path = write_run_report(out_dir)
    except Exception as error:  # the run itself is done: a report that fails is only said
        say(f"report.html not written: {error}")
        return None
    say(f"report: {path} (open it in a browser; it needs no network)")
    return path


def draw(out_dir: Path, digest: str) -> bool:
    """Judge ``out_dir`` from its files and put its ``report.html`` in place if ``report.json``
    is still the one of ``digest``; True if it did."""
    from hil.report.html import judge_and_write_run_report

    drawing = scratch_path(out_dir)
    page = out_dir / HTML_NAME
    try:
        if report_digest(out_dir) != digest:
            return False
        judge_and_write_run_report(out_dir, drawing)
        with _folder_lock(out_dir):
            if report_digest(out_dir) != digest:  # another run started here meanwhile
                return False
            mine = drawing.stat()
            drawing.replace(page)  # atomic: the old page or this one, never half of one
            if report_digest(out_dir) != digest:  # a run started here as it was renamed
                with contextlib.suppress(OSError):
                    now = page.stat()
                    if (now.st_dev, now.st_ino) == (mine.st_dev, mine.st_ino):
                        page.unlink()
                return False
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
