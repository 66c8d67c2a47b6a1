"""Writes a run to disk as it goes: ``trace.csv``, the bus log and ``report.json``.

The bus log is written by python-can's own writers (the file suffix picks one: ``.blf``, ``.asc``,
``.log``, ``.csv``, ...), so python-can's readers, ``cantools decode`` and CANoe can read it.
Everything is flushed and closed in :meth:`Recorder.close`, which the runner calls in a
``finally``: a Ctrl-C or a dying controller loses nothing recorded until then.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import can

from hil.errors import ConfigError
from hil.trace import BOOL_COLUMNS, COLUMNS, INDEX, TraceRow

TRACE_NAME = "trace.csv"
REPORT_NAME = "report.json"
_BOOL_INDEX = tuple(INDEX[name] for name in COLUMNS if name in BOOL_COLUMNS)
_NAN_INDEX = tuple(INDEX[name] for name in ("estimate_lbf", "latency_s"))


class Recorder:
    """Records one run into ``out_dir``.

    Args:
        out_dir: the folder (created if needed).
        bus_log: the bus log's file name; its suffix picks python-can's writer.
    """

    def __init__(self, out_dir: Path, bus_log: str = "bus.blf"):
        self.out_dir = Path(out_dir)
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
            self._trace_file = self.trace_path.open("w", newline="")
        except OSError as error:
            raise ConfigError(f"cannot write the run's files here: {error.strerror}",
                              source=str(self.out_dir)) from None
        self._trace = csv.writer(self._trace_file)
        self._trace.writerow(COLUMNS)
        self._bus_log = can.Logger(str(self.bus_log_path))
        self._closed = False

    def on_sample(self, row: TraceRow) -> None:
        """One finished trace row: booleans as 0/1, a value that does not exist as empty."""
        # Once per sample in the loop: index the few special columns (by name, through INDEX)
        # instead of formatting every cell in Python (csv writes floats with repr, which
        # round-trips exactly).
        cells = list(row)
        for i in _BOOL_INDEX:
            cells[i] = 1 if cells[i] else 0
        for i in _NAN_INDEX:
            if cells[i] != cells[i]:
                cells[i] = ""
        self._trace.writerow(cells)

    def on_frame(self, msg: can.Message) -> None:
        """One frame sent or received (its timestamp already in run time)."""
        self._bus_log.on_message_received(msg)

    def close(self) -> None:
        """Flush and close the trace and the bus log; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        # flush, not fsync: what must survive is a Ctrl-C or a dying controller, which the OS's
        # page cache does; an fsync cost a tenth of a second per run for power cuts.
        try:
            self._trace_file.flush()
        finally:
            self._trace_file.close()
            self._bus_log.stop()

    def write_report(self, report: dict[str, Any]) -> None:
        """Write ``report.json`` atomically (a reader never sees half a report)."""
        tmp = self.report_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
        tmp.replace(self.report_path)
