"""Writes a run to disk as it goes: ``trace.csv``, the bus log and ``report.json``.

The bus log is written by python-can's own writers (the file suffix picks one: ``.blf``, ``.asc``,
``.log``, ``.csv``, ...), so python-can's readers, ``cantools decode`` and CANoe can read it; a
``.blf`` by :class:`BusLogBLF`, python-can's BLF writer with a cheaper path for a run's frames and
its containers compressed off the loop's thread. The trace is written by :class:`TraceWriter`,
byte for byte what a ``csv.writer`` row a sample wrote, in batches.

What a run folder promises (``docs/reliability.md``):

- It never shows an earlier run's verdict beside this run's files: when the recorder opens the
  folder it replaces ``report.json`` by a report whose verdict is ``incomplete`` and removes the
  earlier ``report.html`` (and the earlier run's bus log, if it had another name). The real
  report replaces the marker atomically when the run ends, with a digest of every file.
- What was recorded survives a SIGKILL to within :data:`FLUSH_INTERVAL_S` (plus one sample):
  the trace and the bus log are handed to the OS at most that long apart, from the loop thread
  right after a finished sample (the moment furthest from the next deadline), never per frame
  (the BLF container then closed is written by its thread a moment later).
  Everything is flushed and closed in :meth:`Recorder.close`, which the runner calls in a
  ``finally``: a Ctrl-C, SIGTERM or a dying controller loses nothing.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import os
import queue
import re
import struct
import threading
import time
import zlib
from collections.abc import Sequence
from itertools import chain
from pathlib import Path
from typing import Any, TextIO

import can
import numpy as np
from can.io import blf

from hil.errors import ConfigError
from hil.faults.schedule import FaultSchedule
from hil.trace import BOOL_COLUMNS, COLUMNS, INDEX, TRACE_COLUMNS, TraceRow

TRACE_NAME = "trace.csv"
REPORT_NAME = "report.json"
#: The bus log's BLF container size (python-can's default is 128 KiB); see :class:`Recorder`.
BLF_CONTAINER_BYTES = 32 * 1024
#: zlib's level for the bus log's BLF containers (python-can's default, -1, is 6): level 1 takes
#: half the CPU for a file about 1.24x the size (bench/bench_blf_container.py).
BLF_COMPRESSION_LEVEL = 1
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


#: Rows formatted together in real time: the loop's one burst of text, about 0.1 ms every 16
#: samples, whatever the rate (a row at a time costs a third more, bench/bench_trace_writer.py).
TRACE_BATCH_ROWS = 16
# A row's numbers as csv.writer wrote them: a float by its repr (which round-trips exactly), a
# boolean column as 0/1. The 13 floats' reprs are most of a row's cost; formatting a whole batch
# with one %-operation is what saves the per-row Python work (bench/bench_trace_writer.py).
_NUMBERS = ",".join("%d" if name in BOOL_COLUMNS else "%r" for name in COLUMNS) + ","
_NCOLS = len(COLUMNS)
# Anything but a finite number's characters (nan, inf, None, True, a string) sends the batch
# down csv.writer's path, row by row, so that such a cell is written exactly as before.
_NOT_A_NUMBER = re.compile(r"[^0-9.,e+\-\r\n]")
_PLAIN_NAMES = re.compile(r"[A-Za-z0-9_.+:-]*")
#: From this many rows a batch is formatted by column (:func:`_by_columns`).
_BY_COLUMNS_ROWS = 256
#: Rows formatted together in a fast run (its loop has no deadline to keep).
FAST_TRACE_BATCH_ROWS = 4096
_BOOL_SET = frozenset(_BOOL_INDEX)
_NAN_SET = frozenset(_NAN_INDEX)
_BOOL_TYPE, _FLOAT_TYPE = {bool}, {float}
_BOOLISH = frozenset((bool, np.bool_))
_BOOL_TEXT = {True: "1", False: "0"}


class TraceWriter:
    """``trace.csv``'s text, byte for byte what one ``csv.writer`` row a sample wrote, at a
    fraction of the cost: the rows wait as the loop handed them over (one ``list.append``) and
    are formatted :data:`TRACE_BATCH_ROWS` at a time. :meth:`flush` writes whatever waits.

    Booleans are written 0/1 and the cells that may not exist (``estimate_lbf``, ``latency_s``,
    ``fill_effective``, ``vent_effective``) empty when NaN; any other NaN reads ``nan``.

    Args:
        file: the open text file (``newline=""``); the header is written at once.
        faults: the run's faults, named in the ``faults`` column at each sample.
        batch_rows: rows formatted together.
    """

    def __init__(self, file: TextIO, faults: FaultSchedule | None = None,
                 batch_rows: int = TRACE_BATCH_ROWS):
        self._file = file
        self._faults = faults or FaultSchedule()
        self._batch_rows = batch_rows
        self._rows: list[TraceRow] = []
        self._csv_text = io.StringIO()
        self._csv = csv.writer(self._csv_text)
        self._names: dict[str, str] = {"": ""}
        self._file.write(self._csv_line(TRACE_COLUMNS))

    def add(self, row: TraceRow) -> None:
        """One finished row (written at the latest by the next :meth:`flush`)."""
        rows = self._rows
        rows.append(row)
        if len(rows) >= self._batch_rows:
            self.write_waiting()

    def write_waiting(self) -> None:
        """Format the waiting rows and hand them to the file object (not yet to the OS)."""
        rows = self._rows
        n = len(rows)
        if n:
            text = format_rows(rows, self._faults, self)
            # Out of the waiting rows before the write, not after: a Ctrl-C that comes during
            # the write is raised when it returns, and close() would then write them twice.
            del rows[:n]
            self._file.write(text)

    def flush(self) -> None:
        """Everything so far to the OS."""
        self.write_waiting()
        self._file.flush()

    def close(self) -> None:
        """Flush and close the file (the rows waiting are written first)."""
        try:
            self.flush()
        finally:
            self._file.close()

    @property
    def closed(self) -> bool:
        return self._file.closed

    def _csv_line(self, cells: Sequence[Any]) -> str:
        self._csv_text.seek(0)
        self._csv_text.truncate()
        self._csv.writerow(cells)
        return self._csv_text.getvalue()

    def csv_row(self, row: TraceRow, names: str) -> str:
        """One row as the recorder wrote it with ``csv.writer`` (the reference, and the path
        for a row :func:`format_rows` cannot write as plain numbers)."""
        cells = list(row)
        for i in _BOOL_INDEX:
            cells[i] = 1 if cells[i] else 0
        for i in _NAN_INDEX:
            if cells[i] != cells[i]:
                cells[i] = ""
        cells.append(names)
        return self._csv_line(cells)

    def names_cell(self, names: str) -> str | None:
        """The ``faults`` cell's text as csv writes it, or None where it needs quoting."""
        cell = self._names.get(names)
        if cell is None and _PLAIN_NAMES.fullmatch(names):
            cell = self._names[names] = names
        return cell


def format_rows(rows: Sequence[TraceRow], faults: FaultSchedule, writer: TraceWriter) -> str:
    """``rows`` as ``trace.csv``'s lines (see :class:`TraceWriter`)."""
    n = len(rows)
    if n >= _BY_COLUMNS_ROWS:
        text = _by_columns(rows, faults, writer)
        if text is not None:
            return text
    # %d writes a bool (numpy's too) as csv did, 1 if true else 0, but not 0.5 or 2: a batch
    # with anything else in a boolean column goes through csv.writer whole.
    try:
        columns = list(zip(*rows, strict=True))
    except ValueError:  # rows of different lengths
        columns = []
    if len(columns) != _NCOLS or not all(set(map(type, columns[i])) <= _BOOLISH
                                         for i in _BOOL_INDEX):
        return "".join(writer.csv_row(row, faults.names_at(row.t_s) if faults else "")
                       for row in rows)
    if not faults:
        flat = tuple(chain.from_iterable(rows))
        if len(flat) == n * _NCOLS:
            try:
                text = ((_NUMBERS + "\r\n") * n) % flat
            except (TypeError, ValueError):
                text = None
            if text is not None and _NOT_A_NUMBER.search(text) is None:
                return text
    lines = []
    for row in rows:
        names = faults.names_at(row.t_s) if faults else ""
        cell = writer.names_cell(names)
        line = None
        if cell is not None and len(row) == _NCOLS:
            try:
                line = _NUMBERS % row
            except (TypeError, ValueError):
                line = None
            if line is not None and _NOT_A_NUMBER.search(line) is not None:
                line = None
        lines.append(writer.csv_row(row, names) if line is None else f"{line}{cell}\r\n")
    return "".join(lines)


def _by_columns(rows: Sequence[TraceRow], faults: FaultSchedule,
                writer: TraceWriter) -> str | None:
    """Many rows by column: a float column's repr is taken once per run of equal values (most
    columns hold one value for seconds: the setpoint, the deadband, the weight, the air), which
    is where a row's cost goes. Exact only for what it accepts: every float column's cells are
    Python floats (a float64 array of them holds the very same values, so their reprs are the
    cells' own) and every boolean column's are bools; anything else (an int, a numpy scalar,
    None) and a faults cell that needs quoting return None, for the row-wise path."""
    n = len(rows)
    try:
        columns = list(zip(*rows, strict=True))  # a row of another length: ValueError
    except ValueError:
        return None
    if len(columns) != _NCOLS:
        return None
    texts: list[Sequence[str]] = []
    for j, column in enumerate(columns):
        kinds = set(map(type, column))
        if j in _BOOL_SET:
            if kinds != _BOOL_TYPE:
                return None
            texts.append(list(map(_BOOL_TEXT.__getitem__, column)))
            continue
        if kinds != _FLOAT_TYPE:
            return None
        values = np.fromiter(column, dtype=float, count=n)
        bits = values.view(np.int64)  # equal bits, equal repr (-0.0 and 0.0 differ)
        starts = np.flatnonzero(np.concatenate(([True], bits[1:] != bits[:-1])))
        if 2 * len(starts) > n:  # mostly changing: no runs worth finding
            text = list(map(repr, column))
            if j in _NAN_SET and "nan" in text:
                text = ["" if t == "nan" else t for t in text]
        else:
            runs = list(map(repr, values[starts].tolist()))
            if j in _NAN_SET:
                runs = ["" if t == "nan" else t for t in runs]
            lengths = np.diff(np.append(starts, n))
            text = np.repeat(np.array(runs, dtype=object), lengths).tolist()
        texts.append(text)
    if faults:
        cells = [writer.names_cell(faults.names_at(t)) for t in columns[0]]
        if None in cells:
            return None
        texts.append(cells)
    else:
        texts.append(("",) * n)
    return "\r\n".join(map(",".join, zip(*texts, strict=True))) + "\r\n"


# One classic CAN data frame's BLF object, as python-can's BLFWriter packs it in three structs
# (object header, its v1 header, CAN_MESSAGE): the constant head once, the rest in one pack.
_BLF_HEAD = (blf.OBJ_HEADER_BASE_STRUCT.pack(
    b"LOBJ", blf.OBJ_HEADER_BASE_STRUCT.size + blf.OBJ_HEADER_V1_STRUCT.size, 1,
    blf.OBJ_HEADER_BASE_STRUCT.size + blf.OBJ_HEADER_V1_STRUCT.size + blf.CAN_MSG_STRUCT.size,
    blf.CAN_MESSAGE) + blf.OBJ_HEADER_V1_STRUCT.pack(blf.TIME_ONE_NANS, 0, 0, 0)[:-8])
_BLF_TAIL = struct.Struct("<Q" + blf.CAN_MSG_STRUCT.format.lstrip("<"))
_BLF_OBJECT_BYTES = len(_BLF_HEAD) + _BLF_TAIL.size


class BusLogBLF(can.BLFWriter):
    """python-can's BLF writer with a cheaper path for the frames a run logs: a classic CAN
    data frame on an integer channel is packed in one call instead of three plus
    ``channel2int``; every other frame goes through python-can's own code. With the same
    ``compression_level`` and no ``compress_in_thread``, the file's bytes are python-can's for
    the same frames (``tests/runner/test_recorder_files.py``).

    Args:
        file: the path.
        compression_level: zlib's level for each container (python-can's default is -1, 6).
        compress_in_thread: compress and write each container on a thread of the writer's
            own (zlib lets go of the GIL meanwhile), so that the thread that logs frames never
            waits for zlib; :meth:`stop` waits for it. A container closed early that is
            smaller than ``inline_below_bytes`` (a flush of a slow run: zlib takes
            microseconds) is written and flushed at once on the calling thread when the
            writer's thread has nothing waiting, so that it is in the file (safe from a
            SIGKILL) when :meth:`_flush` returns, as without the thread.
    """

    def __init__(self, file: str, compression_level: int = -1,
                 compress_in_thread: bool = False, inline_below_bytes: int = 4096):
        super().__init__(file, compression_level=compression_level)
        self._inline_below_bytes = inline_below_bytes
        # Containers handed to the thread and written by it; each counter is written by one
        # thread only, so equal means the thread is idle.
        self._handed = self._done = 0
        self._containers: queue.SimpleQueue | None = None
        self._worker: threading.Thread | None = None
        self._worker_error: BaseException | None = None
        if compress_in_thread:
            self._containers = queue.SimpleQueue()
            self._worker = threading.Thread(target=self._write_containers,
                                            name="blf-containers", daemon=True)
            self._worker.start()

    def _flush(self) -> None:
        """Close the open container: compress and write it (or hand it to the thread)."""
        if self.file.closed:
            return
        error = self._worker_error
        if error is not None:
            raise error
        buffer = b"".join(self._buffer)
        if not buffer:
            return
        size = self.max_container_size
        container = memoryview(buffer)[:size]
        tail = buffer[size:]
        self._buffer = [tail]
        self._buffer_size = len(tail)
        self.uncompressed_size += (blf.OBJ_HEADER_BASE_STRUCT.size
                                   + blf.LOG_CONTAINER_STRUCT.size + len(container))
        if self._containers is None:
            self._write_container(container)
        elif len(container) < self._inline_below_bytes and self._handed == self._done:
            self._write_container(container)
            self.file.flush()
        else:
            self._handed += 1
            self._containers.put(container)

    def _write_container(self, container: memoryview) -> None:
        # python-can's container object, in one write instead of four
        if self.compression_level:
            data = zlib.compress(container, self.compression_level)
            method = blf.ZLIB_DEFLATE
        else:
            data, method = bytes(container), blf.NO_COMPRESSION
        obj_size = blf.OBJ_HEADER_BASE_STRUCT.size + blf.LOG_CONTAINER_STRUCT.size + len(data)
        self.file.write(b"".join((
            blf.OBJ_HEADER_BASE_STRUCT.pack(b"LOBJ", blf.OBJ_HEADER_BASE_STRUCT.size, 1,
                                            obj_size, blf.LOG_CONTAINER),
            blf.LOG_CONTAINER_STRUCT.pack(method, len(container)), data,
            b"\x00" * (obj_size % 4))))

    def _write_containers(self) -> None:
        containers = self._containers
        while (container := containers.get()) is not None:
            if isinstance(container, threading.Event):  # a flush: all before it is written
                container.set()
                continue
            if self._worker_error is None:
                try:
                    self._write_container(container)
                    self.file.flush()
                except BaseException as error:  # for the logging thread to raise
                    self._worker_error = error
            self._done += 1

    @property
    def threaded(self) -> bool:
        """Containers are written (and flushed) by the writer's own thread."""
        return self._containers is not None

    def written(self, timeout_s: float | None = None) -> bool:
        """Wait until every container closed so far is in the file (always so without the
        thread); False if ``timeout_s`` passed first."""
        if self._containers is None:
            return True
        done = threading.Event()
        self._containers.put(done)
        return done.wait(timeout_s)

    def stop(self) -> None:
        """Write the last container, wait for the thread, write the header, close."""
        try:
            self._flush()
        finally:
            if self._worker is not None:
                self._containers.put(None)
                self._worker.join()
                self._worker = None
        error = self._worker_error
        if error is not None:
            self._worker_error = None
            raise error
        super().stop()  # python-can's: its _flush finds nothing left, then the header

    def on_message_received(self, msg: can.Message) -> None:
        channel = msg.channel
        ts = msg.timestamp
        if (msg.is_error_frame or msg.is_fd or type(channel) is not int or ts is None
                or len(msg.data) > 8):
            super().on_message_received(msg)
            return
        start = self.start_timestamp
        if start is None:
            # python-can's truncation to milliseconds (BLF's start time precision)
            start = self.start_timestamp = int(ts * 1000) / 1000
        self.stop_timestamp = ts
        flags = 0 if msg.is_rx else blf.DIR
        if msg.is_remote_frame:
            flags |= blf.REMOTE_FLAG
        arb_id = msg.arbitration_id | blf.CAN_MSG_EXT if msg.is_extended_id else (
            msg.arbitration_id)
        buffer = self._buffer
        buffer.append(_BLF_HEAD)
        buffer.append(_BLF_TAIL.pack(max(int((ts - start) * 1e9), 0), channel + 1, flags,
                                     msg.dlc, arb_id, bytes(msg.data)))
        self._buffer_size += _BLF_OBJECT_BYTES
        self.object_count += 1
        if self._buffer_size >= self.max_container_size:
            self._flush()


class Recorder:
    """Records one run into ``out_dir``.

    Args:
        out_dir: the folder (created if needed).
        bus_log: the bus log's file name; its suffix picks python-can's writer.
        started: the report to leave in the folder until the run ends (its verdict is set to
            ``incomplete``); see :func:`hil.runner.run.started_report`.
        flush_interval_s: the longest wall time between two flushes of the trace and bus log.
        faults: the run's faults, named in the trace's ``faults`` column at each sample.
        trace_batch_rows: trace rows formatted together (:class:`TraceWriter`): the default
            bounds the loop's burst of text in real time; a fast run passes
            :data:`FAST_TRACE_BATCH_ROWS`, which formats them by column, at half the cost.
    """

    def __init__(self, out_dir: Path, bus_log: str = "bus.blf",
                 started: dict[str, Any] | None = None,
                 flush_interval_s: float = FLUSH_INTERVAL_S,
                 faults: FaultSchedule | None = None,
                 trace_batch_rows: int = TRACE_BATCH_ROWS):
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
        self._trace = TraceWriter(self._trace_file, self._faults, trace_batch_rows)
        # BLF: each container is compressed on the writer's own thread, not the loop's (the
        # loop's longest wait in the writer falls from about 0.5 ms to tens of µs:
        # bench/bench_blf_container.py), and at zlib's fastest level.
        self._bus_log = (BusLogBLF(str(self.bus_log_path), compression_level=BLF_COMPRESSION_LEVEL,
                                   compress_in_thread=True)
                         if suffix.lower() == ".blf" else can.Logger(str(self.bus_log_path)))
        if hasattr(self._bus_log, "max_container_size"):
            # A quarter of python-can's 128 KiB: a quarter of the work at once and of the frames
            # held in memory, for a file 4 % larger.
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
        """One finished trace row (:class:`TraceWriter`: booleans as 0/1, a value that does
        not exist as empty)."""
        if self.write_error is not None:
            return
        try:
            self._trace.add(row)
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
        writer = self._bus_log
        # The bus log first, so that its writer's thread is at work while the trace goes out
        # (a trace row on disk then has its frames there about as soon as it does).
        # BLF buffers a container's worth of frames before it compresses them (a minute of a
        # real-time run); BusLogBLF closes the open one early (and its thread writes it, then
        # flushes); for python-can's own writers (a .blf.gz), their method where it exists.
        # Text writers only need a flush.
        try:
            close_container = getattr(writer, "_flush", None)
            if callable(close_container):
                close_container()
            file = getattr(writer, "file", None)
            if file is not None and not file.closed and not getattr(writer, "threaded", False):
                file.flush()
        except OSError as error:
            self._failed(self.bus_log_path.name, error)
            return
        try:
            self._trace.flush()
        except OSError as error:
            self._failed(TRACE_NAME, error)

    def close(self) -> None:
        """Flush and close the trace and the bus log; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        # flush, not fsync: what must survive is a Ctrl-C or a dying controller, which the OS's
        # page cache does; an fsync cost a tenth of a second per run for power cuts.
        try:
            if self.write_error is None:  # after a failed write, nothing more is written
                self._trace.write_waiting()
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
