"""The recorder's files at their source (issue 12): ``trace.csv`` byte for byte what one
``csv.writer`` row a sample wrote (the reference below is that code, as it was), the BLF bus
log byte for byte python-can's for the same frames, and a run stopped by SIGINT or SIGTERM in
the middle keeps every row and frame it made.
"""

from __future__ import annotations

import csv
import io
import json
import math
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest

from hil.faults.schedule import FaultSchedule, FaultWindow
from hil.runner.recorder import (
    BLF_COMPRESSION_LEVEL,
    FAST_TRACE_BATCH_ROWS,
    BusLogBLF,
    Recorder,
    TraceWriter,
)
from hil.trace import BOOL_COLUMNS, COLUMNS, INDEX, TRACE_COLUMNS, TraceRow

_BOOL = tuple(INDEX[n] for n in COLUMNS if n in BOOL_COLUMNS)
_NAN = tuple(INDEX[n] for n in ("estimate_lbf", "latency_s", "fill_effective", "vent_effective"))


def csv_reference(rows, faults: FaultSchedule) -> str:
    """The trace as the recorder wrote it before (b911b49): one csv.writer row a sample."""
    out = io.StringIO(newline="")
    writer = csv.writer(out)
    writer.writerow(TRACE_COLUMNS)
    for row in rows:
        cells = list(row)
        for i in _BOOL:
            cells[i] = 1 if cells[i] else 0
        for i in _NAN:
            if cells[i] != cells[i]:
                cells[i] = ""
        cells.append(faults.names_at(row.t_s) if faults else "")
        writer.writerow(cells)
    return out.getvalue()


def written(rows, faults: FaultSchedule, batch_rows: int, tmp_path: Path,
            flush_every: int | None = None) -> str:
    path = tmp_path / f"trace-{batch_rows}.csv"
    writer = TraceWriter(path.open("w", newline=""), faults, batch_rows=batch_rows)
    for i, row in enumerate(rows, 1):
        writer.add(row)
        if flush_every and i % flush_every == 0:
            writer.flush()
    writer.close()
    return path.read_bytes().decode()


def plain_rows(n: int, rng: random.Random) -> list[TraceRow]:
    """Rows as a run makes them: Python floats (long runs of one value in most columns, some
    NaN where a reply is missing) and bools."""
    rows = []
    air = 2.73
    for k in range(n):
        if rng.random() < 0.05:
            air -= rng.random() * 1e-3
        missed = rng.random() < 0.1
        rows.append(TraceRow(
            k * 0.1, 45.0 if k < n // 2 else 30.0, 1.25, rng.gauss(45, 1), round(rng.gauss(45, 1),
                                                                               2),
            math.nan if missed else rng.gauss(45, 0.5), rng.random() < 0.3, rng.random() < 0.3,
            k > n // 3, 60.00000000000001, air, 0.0008551007658128142,
            math.nan if missed else rng.random() * 1e-4, 0.0,
            0.0 if k % 7 else 1.0, -0.0 if k % 11 == 0 else 0.0, False, k % 13 == 0, True))
    return rows


ODD_CELLS = [0, 2, -3, 1e16, 1e-5, 123456789.123, -0.0, math.inf, -math.inf, math.nan,
             np.float64(1.5), np.float64(math.nan), True, False, None, 5e-324, 0.1 + 0.2]


def odd_rows(n: int, rng: random.Random) -> list[TraceRow]:
    """Rows with what a run does not make but the old writer took: ints, numpy scalars, None,
    infinities, NaN outside the columns written empty, bools in float columns, numpy bools
    and 0/1 in boolean columns."""
    rows = plain_rows(n, rng)
    out = []
    for row in rows:
        cells = list(row)
        for _ in range(rng.randrange(3)):
            j = rng.randrange(1, len(cells))  # t_s stays a time: faults are looked up by it
            if j in _BOOL:
                cells[j] = rng.choice([np.bool_(True), np.bool_(False), 0, 1, True, False,
                                       0.5, 2, -1.0, math.nan, None])
            else:
                cells[j] = rng.choice(ODD_CELLS)
        out.append(TraceRow(*cells))
    return out


FAULTS = FaultSchedule((FaultWindow("valve.fill_stuck_open", 3.0, 9.0),
                        FaultWindow("sensor.spike", 5.0, None)))


@pytest.mark.parametrize("batch_rows", [1, 64, FAST_TRACE_BATCH_ROWS])
@pytest.mark.parametrize("faults", [FaultSchedule(), FAULTS], ids=["no faults", "faults"])
@pytest.mark.parametrize("make", [plain_rows, odd_rows])
def test_the_trace_is_byte_for_byte_what_csv_writer_wrote(tmp_path, batch_rows, faults, make):
    rows = make(3000, random.Random(f"{batch_rows}{make.__name__}{bool(faults)}"))
    assert written(rows, faults, batch_rows, tmp_path, flush_every=700) == csv_reference(
        rows, faults)


def test_a_fault_name_that_needs_quoting_is_quoted_as_csv_did(tmp_path):
    faults = FaultSchedule((FaultWindow('odd,"kind"', 0.0, None),))
    rows = plain_rows(600, random.Random(1))
    for batch_rows in (1, FAST_TRACE_BATCH_ROWS):
        assert written(rows, faults, batch_rows, tmp_path) == csv_reference(rows, faults)


def test_rows_waiting_in_a_batch_are_in_the_file_after_a_flush(tmp_path):
    recorder = Recorder(tmp_path, flush_interval_s=3600.0,
                        trace_batch_rows=FAST_TRACE_BATCH_ROWS)
    rows = plain_rows(10, random.Random(2))
    for row in rows:
        recorder.on_sample(row)
    assert len((tmp_path / "trace.csv").read_text().splitlines()) <= 1  # the rows wait
    recorder.flush()
    # Read while the recorder is still open, as after a SIGKILL.
    assert (tmp_path / "trace.csv").read_bytes().decode() == csv_reference(rows, FaultSchedule())
    recorder.close()


class _CtrlCDuringWrite:
    """A text file whose first write completes and then raises KeyboardInterrupt, as a Ctrl-C
    that arrives while the write runs is raised when it returns."""

    def __init__(self, path: Path):
        self._file = path.open("w", newline="")
        self.interrupted = False

    def write(self, text: str) -> int:
        written = self._file.write(text)
        if not self.interrupted and text.count("\n") > 1:  # a batch, not the header
            self.interrupted = True
            raise KeyboardInterrupt
        return written

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    @property
    def closed(self) -> bool:
        return self._file.closed


@pytest.mark.parametrize("batch_rows", [16, FAST_TRACE_BATCH_ROWS])
def test_a_ctrl_c_during_a_batch_write_writes_each_row_once(tmp_path, batch_rows):
    rows = plain_rows(batch_rows + 5, random.Random(3))
    file = _CtrlCDuringWrite(tmp_path / "trace.csv")
    writer = TraceWriter(file, FaultSchedule(), batch_rows=batch_rows)
    with pytest.raises(KeyboardInterrupt):
        for row in rows:
            writer.add(row)
    assert file.interrupted
    done = batch_rows  # the loop stopped at the row whose add wrote the batch
    writer.close()  # what the runner's finally does
    text = (tmp_path / "trace.csv").read_bytes().decode()
    assert text == csv_reference(rows[:done], FaultSchedule())


def frames(n: int) -> list[can.Message]:
    """A run's frames and the odd ones python-can's own code packs: remote, extended,
    error, FD, a string channel, no channel."""
    out = []
    for i in range(n):
        msg = can.Message(timestamp=1000.0 + i * 0.05, arbitration_id=0x100 + i % 3,
                          is_rx=bool(i % 2), data=bytes((i % 256, 7, 0, 0, 3, i % 5, 1, 2)),
                          is_extended_id=False)
        msg.channel = 0
        if i % 97 == 0:
            msg = can.Message(timestamp=msg.timestamp, arbitration_id=0x1ABCDE, dlc=3,
                              is_remote_frame=True, is_extended_id=True, channel=1)
        elif i % 101 == 0:
            msg = can.Message(timestamp=msg.timestamp, is_error_frame=True, channel=0)
        elif i % 103 == 0:
            msg = can.Message(timestamp=msg.timestamp, arbitration_id=0x55, is_fd=True,
                              data=bytes(range(12)), channel="can2")
        elif i % 107 == 0:
            msg = can.Message(timestamp=msg.timestamp, arbitration_id=0x56, data=b"\x01\x02",
                              channel=None)
        out.append(msg)
    return out


@pytest.mark.parametrize("level", [-1, BLF_COMPRESSION_LEVEL])
@pytest.mark.parametrize("threaded", [False, True], ids=["inline", "thread"])
def test_the_blf_log_is_byte_for_byte_python_cans(tmp_path, threaded, level):
    messages = frames(5000)
    theirs = can.BLFWriter(str(tmp_path / "theirs.blf"), compression_level=level)
    ours = BusLogBLF(str(tmp_path / "ours.blf"), compression_level=level,
                     compress_in_thread=threaded)
    for writer in (theirs, ours):
        writer.max_container_size = 4096  # many containers, the last one partial
        for msg in messages:
            writer.on_message_received(msg)
        writer.stop()
    assert (tmp_path / "ours.blf").read_bytes() == (tmp_path / "theirs.blf").read_bytes()
    assert len(list(can.LogReader(str(tmp_path / "ours.blf")))) == len(messages)


def test_a_closed_container_is_in_the_file_once_the_thread_wrote_it(tmp_path):
    writer = BusLogBLF(str(tmp_path / "bus.blf"), compress_in_thread=True)
    messages = [m for m in frames(300) if not m.is_fd]  # 14 KiB: the thread's to write
    for msg in messages:
        writer.on_message_received(msg)
    writer._flush()  # what Recorder.flush does
    assert writer.written(timeout_s=10)
    # Read while the writer is still open, as after a SIGKILL.
    assert len(list(can.LogReader(str(tmp_path / "bus.blf")))) == len(messages)
    writer.stop()
    assert writer._worker is None


def test_a_small_flush_is_in_the_file_when_the_flush_returns(tmp_path):
    """A slow run's flush (a few frames) is written on the spot, as without the thread."""
    recorder = Recorder(tmp_path, flush_interval_s=0.0)
    for msg in frames(20):
        recorder.on_frame(msg)
    recorder.flush()
    assert len(list(can.LogReader(str(tmp_path / "bus.blf")))) == 20  # no wait
    recorder.close()


@pytest.mark.parametrize("n", [20, 300], ids=["on the spot", "on the thread"])
def test_a_failed_container_write_reaches_the_recorder(tmp_path, n):
    recorder = Recorder(tmp_path)
    bus_log = recorder._bus_log
    assert bus_log.threaded

    def full_disk(*_args):
        raise OSError(28, "No space left on device")

    bus_log.file.write = full_disk
    for msg in frames(n):
        recorder.on_frame(msg)
    recorder.flush()
    assert bus_log.written(timeout_s=10)
    recorder.on_frame(frames(1)[0])
    recorder.flush()
    assert recorder.write_error is not None and "bus.blf" in recorder.write_error
    assert "No space left" in recorder.write_error
    recorder.close()


# -- a real run stopped mid-way ---------------------------------------------------------------


def _fast_run(out: Path) -> subprocess.Popen:
    # Ten simulated hours: minutes of a fast run, stopped within seconds.
    return subprocess.Popen(
        [sys.executable, "-m", "hil", "run", "--fast", "--no-dashboard", "--scenario",
         "long-mission", "--duration", "36000", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_flushed_rows(out: Path, process: subprocess.Popen, rows: int) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        assert process.poll() is None, process.communicate()
        try:
            if json.loads((out / "report.json").read_text()).get("pid") == process.pid:
                with (out / "trace.csv").open() as handle:
                    if sum(1 for _ in handle) > rows:
                        return
        except (OSError, ValueError):
            pass
        time.sleep(0.05)
    raise AssertionError(f"the run never flushed {rows} rows")


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_fast_run_stopped_mid_way_keeps_every_row_and_frame(tmp_path, sig, code):
    out = tmp_path / "run"
    process = _fast_run(out)
    try:
        _wait_for_flushed_rows(out, process, 2 * FAST_TRACE_BATCH_ROWS)
        on_disk = len((out / "trace.csv").read_text().splitlines()) - 1
        process.send_signal(sig)
        stdout, stderr = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode == code, stdout + stderr
    assert "Traceback" not in stderr
    report = json.loads((out / "report.json").read_text())
    assert report["verdict"] == "aborted" and report["aborted"] is True
    text = (out / "trace.csv").read_text()
    assert text.endswith("\n")
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0] == list(TRACE_COLUMNS)
    rows = rows[1:]
    # Every row the run made, in order, none twice, each whole: more than were on disk when
    # the signal came (what waited in the batch was written at the end).
    assert report["samples"] == len(rows) >= on_disk
    assert all(len(row) == len(TRACE_COLUMNS) for row in rows)
    times = np.array([float(row[0]) for row in rows])
    assert times[0] == 0.0 and np.allclose(np.diff(times), 0.1)
    loadcells = [m for m in can.LogReader(str(out / "bus.blf")) if m.arbitration_id == 0x100]
    # A Ctrl-C may come between a LoadCell's send and its row: that frame is logged too.
    assert len(rows) <= len(loadcells) <= len(rows) + 1
    assert [m.timestamp for m in loadcells[:len(rows)]] == pytest.approx(list(times))
