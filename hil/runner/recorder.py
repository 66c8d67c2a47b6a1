"""Writes a run to disk as it goes: ``trace.csv``, the bus log and ``report.json``.

The bus log is written by python-can's own writers (the file suffix picks one: ``.blf``, ``.asc``,
``.log``, ``.csv``, ...), so python-can's readers, ``cantools decode`` and CANoe can read it.

What a run folder promises (``docs/reliability.md``):

- It never shows an earlier run's verdict beside this run's files: when the recorder opens the
  folder it replaces ``report.json`` by a report whose verdict is ``incomplete`` and removes the
  earlier ``report.html`` (and the earlier run's bus log, if it had another name). The real
  report replaces the marker atomically when the run ends, with a digest of every file.
- What was recorded survives a SIGKILL to within :data:`FLUSH_INTERVAL_S` (plus one sample):
  the trace and the bus log are handed to the OS at most that long apart, from the loop thread
  right after a finished sample (the moment furthest from the next deadline), never per frame.
  Everything is flushed and closed in :meth:`Recorder.close`, which the runner calls in a
  ``finally``: a Ctrl-C, SIGTERM or a dying controller loses nothing.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import json
import os
import time
from pathlib import Path
from typing import Any

import can

from hil.errors import ConfigError
from hil.faults.schedule import FaultSchedule
from hil.trace import BOOL_COLUMNS, COLUMNS, INDEX, TRACE_COLUMNS, TraceRow

TRACE_NAME = "trace.csv"
REPORT_NAME = "report.json"
#: The bus log's BLF container size (python-can's default is 128 KiB); see :class:`Recorder`.
BLF_CONTAINER_BYTES = 32 * 1024
#: The HTML report ``hil run`` and ``hil report`` write beside the files (``hil.report``).
HTML_NAME = "report.html"
#: The longest wall time between two hand-overs of the trace and bus log to the OS.
FLUSH_INTERVAL_S = 0.5
#: ``report.json``'s verdict while the run has not finished (and after it was killed).
INCOMPLETE = "incomplete"
_BOOL_INDEX = tuple(INDEX[name] for name in COLUMNS if name in BOOL_COLUMNS)
_NAN_INDEX = tuple(INDEX[name] for name in ("estimate_lbf", "latency_s", "fill_effective",
                                            "vent_effective"))


def file_digest(path: str | Path) -> dict[str, Any]:
    """``{"bytes": size, "sha256": hex}`` of a file, as ``report.json``'s ``files`` holds."""
    digest = hashlib.sha256()
    size = 0
    with open(path, "rb") as handle:
        while chunk := handle.read(1 << 20):
            digest.update(chunk)
            size += len(chunk)
    return {"bytes": size, "sha256": digest.hexdigest()}


def write_json_atomically(path: Path, document: dict[str, Any]) -> None:
    """Write ``document`` to ``path`` so that a reader (or a kill) never sees half of it."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(json.dumps(document, indent=2, allow_nan=False) + "\n")
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


class Recorder:
    """Records one run into ``out_dir``.

    Args:
        out_dir: the folder (created if needed).
        bus_log: the bus log's file name; its suffix picks python-can's writer.
        started: the report to leave in the folder until the run ends (its verdict is set to
            ``incomplete``); see :func:`hil.runner.run.started_report`.
        flush_interval_s: the longest wall time between two flushes of the trace and bus log.
        faults: the run's faults, named in the trace's ``faults`` column at each sample.
    """

    def __init__(self, out_dir: Path, bus_log: str = "bus.blf",
                 started: dict[str, Any] | None = None,
                 flush_interval_s: float = FLUSH_INTERVAL_S,
                 faults: FaultSchedule | None = None):
        self.out_dir = Path(out_dir)
        self._faults = faults or FaultSchedule()
        suffix = "".join(Path(bus_log).suffixes[-2:]) if bus_log.endswith(".gz") else (
            Path(bus_log).suffix)
        writers = sorted(can.io.logger.MESSAGE_WRITERS)
        if suffix.lower().removesuffix(".gz") not in writers:
            raise ConfigError(
                f"python-can has no writer for {suffix or 'a name without a suffix'!r}; "
                f"use one of {', '.join(writers)}", field="--bus-log")
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self.trace_path = self.out_dir / TRACE_NAME
            self.bus_log_path = self.out_dir / bus_log
            self.report_path = self.out_dir / REPORT_NAME
            # The marker goes in before any file of this run: from here on the folder says
            # "incomplete" until the real report replaces it.
            earlier = self._earlier_files()
            write_json_atomically(self.report_path, {**(started or {}), "verdict": INCOMPLETE})
            for name in earlier:
                with contextlib.suppress(FileNotFoundError):
                    (self.out_dir / name).unlink()
            self._trace_file = self.trace_path.open("w", newline="")
        except OSError as error:
            raise ConfigError(f"cannot write the run's files here: {error.strerror}",
                              source=str(self.out_dir)) from None
        self._trace = csv.writer(self._trace_file)
        self._trace.writerow(TRACE_COLUMNS)
        self._bus_log = can.Logger(str(self.bus_log_path))
        if hasattr(self._bus_log, "max_container_size"):
            # A BLF container is compressed on the thread that fills it, the loop's: a quarter of
            # python-can's 128 KiB cuts that stall (before a 2.3 ms guard before each deadline)
            # about threefold for a file 4 % larger (bench/bench_blf_container.py).
            self._bus_log.max_container_size = BLF_CONTAINER_BYTES
        self._flush_interval_s = flush_interval_s
        self._flush_at = time.perf_counter() + flush_interval_s
        self._closed = False
        #: The first write that failed (a full disk, a yanked drive), for the user; after it the
        #: recorder writes nothing more and the run cannot pass (its files are incomplete).
        self.write_error: str | None = None

    def _failed(self, what: str, error: OSError) -> None:
        if self.write_error is None:
            self.write_error = (f"{self.out_dir}: cannot write {what} "
                                f"({error.strerror or error}); the run's files are incomplete")

    def _earlier_files(self) -> set[str]:
        """The files of an earlier run in this folder that this run will not overwrite: its
        ``report.html``, and its bus log under another name when it is provably that run's
        (its digest matches the earlier report's, or, from before digests, a bus log suffix).
        A report is data, not a list of files to delete: nothing else is taken from it."""
        names = {HTML_NAME}
        with contextlib.suppress(OSError, ValueError, AttributeError, TypeError):
            earlier = json.loads(self.report_path.read_text())
            log = str((earlier.get("bus") or {}).get("log") or "")
            path = self.out_dir / log
            if not log or log != path.name or log in (TRACE_NAME, REPORT_NAME, HTML_NAME,
                                                       self.bus_log_path.name):
                return names
            digest = (earlier.get("files") or {}).get(log)
            if digest is not None:
                if path.is_file() and file_digest(path) == digest:
                    names.add(log)
            elif path.suffix.lower() in can.io.logger.MESSAGE_WRITERS:
                names.add(log)
        return names

    def on_sample(self, row: TraceRow) -> None:
        """One finished trace row: booleans as 0/1, a value that does not exist as empty."""
        if self.write_error is not None:
            return
        # Once per sample in the loop: index the few special columns (by name, through INDEX)
        # instead of formatting every cell in Python (csv writes floats with repr, which
        # round-trips exactly).
        cells = list(row)
        for i in _BOOL_INDEX:
            cells[i] = 1 if cells[i] else 0
        for i in _NAN_INDEX:
            if cells[i] != cells[i]:
                cells[i] = ""
        cells.append(self._faults.names_at(row.t_s) if self._faults else "")
        try:
            self._trace.writerow(cells)
        except OSError as error:
            self._failed(TRACE_NAME, error)
            return
        # A finished sample is the loop's quietest moment (its reply is in, the next deadline
        # is a period away): flush here, on the wall clock, at most every interval.
        if time.perf_counter() >= self._flush_at:
            self.flush()

    def on_frame(self, msg: can.Message) -> None:
        """One frame sent or received (its timestamp already in run time)."""
        if self.write_error is not None:
            return
        try:
            self._bus_log.on_message_received(msg)
        except OSError as error:
            self._failed(self.bus_log_path.name, error)

    def flush(self) -> None:
        """Hand everything recorded so far to the OS (a SIGKILL then loses nothing of it).

        Not an fsync: what must survive is the process dying, which the page cache does.
        """
        self._flush_at = time.perf_counter() + self._flush_interval_s
        if self.write_error is not None:
            return
        try:
            self._trace_file.flush()
        except OSError as error:
            self._failed(TRACE_NAME, error)
            return
        writer = self._bus_log
        # BLF buffers up to 128 kB of frames before it compresses them into a container (two
        # minutes of a real-time run); python-can has no public call to close a container
        # early, so its own method is used where it exists. Text writers only need a flush.
        try:
            close_container = getattr(writer, "_flush", None)
            if callable(close_container):
                close_container()
            file = getattr(writer, "file", None)
            if file is not None and not file.closed:
                file.flush()
        except OSError as error:
            self._failed(self.bus_log_path.name, error)

    def close(self) -> None:
        """Flush and close the trace and the bus log; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        # flush, not fsync: what must survive is a Ctrl-C or a dying controller, which the OS's
        # page cache does; an fsync cost a tenth of a second per run for power cuts.
        try:
            self._trace_file.flush()
        except OSError as error:
            self._failed(TRACE_NAME, error)
        finally:
            try:
                self._trace_file.close()
            except OSError as error:
                self._failed(TRACE_NAME, error)
            try:
                self._bus_log.stop()
            except OSError as error:
                self._failed(self.bus_log_path.name, error)
                # python-can's writer raised before closing its file: close it, or the
                # descriptor stays open (and the full file system busy) for the process's life
                file = getattr(self._bus_log, "file", None)
                if file is not None:
                    with contextlib.suppress(OSError):
                        file.close()

    def digests(self) -> dict[str, dict[str, Any]]:
        """Size and sha256 of the trace and the bus log (after :meth:`close`), by file name."""
        return {p.name: file_digest(p) for p in (self.trace_path, self.bus_log_path)
                if p.exists()}

    def write_report(self, report: dict[str, Any]) -> None:
        """Replace the marker by the run's ``report.json``, atomically (a reader never sees
        half a report, and a failed write leaves no temporary file)."""
        try:
            write_json_atomically(self.report_path, report)
        except OSError as error:
            self._failed(REPORT_NAME, error)
