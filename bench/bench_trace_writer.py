"""The trace writer alone: CPU per row of ``trace.csv``, the recorder's way against a
``csv.writer`` row per sample (the way before, kept here as the reference), side by side in one
run, on the rows of a real fast paper run. The files are compared byte for byte.

With ``--runs N``, also N whole fast paper runs (``run_bench`` with files, KF ±1.25) with the
recorder as it is against the recorder as it was (a ``csv.writer`` row a sample and python-can's
BLF writer compressing on the loop's thread), in alternation: CPU of the whole call.

Usage: ``.venv/bin/python bench/bench_trace_writer.py [--rounds 7] [--runs 0]``
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from machine import describe  # noqa: E402

from hil.faults.schedule import FaultSchedule  # noqa: E402
from hil.runner.recorder import (  # noqa: E402
    FAST_TRACE_BATCH_ROWS,
    TRACE_BATCH_ROWS,
    TraceWriter,
)
from hil.trace import BOOL_COLUMNS, COLUMNS, INDEX, TRACE_COLUMNS, TraceRow  # noqa: E402

_BOOL = tuple(INDEX[n] for n in COLUMNS if n in BOOL_COLUMNS)
_NAN = tuple(INDEX[n] for n in ("estimate_lbf", "latency_s", "fill_effective", "vent_effective"))


class CsvRows:
    """The recorder's trace before this bench (b911b49): one ``csv.writer`` row a sample."""

    def __init__(self, path: Path, faults: FaultSchedule):
        self._file = path.open("w", newline="")
        self._csv = csv.writer(self._file)
        self._csv.writerow(TRACE_COLUMNS)
        self._faults = faults

    def add(self, row: TraceRow) -> None:
        cells = list(row)
        for i in _BOOL:
            cells[i] = 1 if cells[i] else 0
        for i in _NAN:
            if cells[i] != cells[i]:
                cells[i] = ""
        cells.append(self._faults.names_at(row.t_s) if self._faults else "")
        self._csv.writerow(cells)

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def paper_rows() -> list[TraceRow]:
    """The rows of one fast paper run (KF ±1.25, seed 0), as the loop handed them over."""
    from hil.runner.run import RunOptions, run_bench

    rows: list[TraceRow] = []

    def collect(loop) -> None:
        loop.on_sample = rows.append

    run_bench(RunOptions(controller="kf", deadband_lbf=1.25, seed=0), on_loop=collect)
    return rows


def one(kind: str, rows: list[TraceRow], path: Path, flush_every: int) -> float:
    """CPU seconds to write ``rows`` (flushed every ``flush_every`` rows, as a run on the wall
    clock's interval would), close included."""
    start = time.process_time()
    if kind == "csv":
        writer = CsvRows(path, FaultSchedule())
    else:
        batch = FAST_TRACE_BATCH_ROWS if kind == "fast" else TRACE_BATCH_ROWS
        writer = TraceWriter(path.open("w", newline=""), FaultSchedule(), batch_rows=batch)
    add = writer.add
    for i, row in enumerate(rows, 1):
        add(row)
        if i % flush_every == 0:
            writer.flush()
    writer.close()
    return time.process_time() - start


class _CsvTrace(CsvRows):
    """The recorder's trace as it was, behind :class:`TraceWriter`'s calls."""

    def __init__(self, file, faults, batch_rows=None):
        self._file = file
        self._csv = csv.writer(file)
        self._csv.writerow(TRACE_COLUMNS)
        self._faults = faults

    def write_waiting(self) -> None:
        pass


@contextlib.contextmanager
def recorder_before():
    """The recorder as it was: csv rows, python-can's BLF writer on the loop's thread."""
    import can

    from hil.runner import recorder

    saved = recorder.TraceWriter, recorder.BusLogBLF
    recorder.TraceWriter = _CsvTrace
    recorder.BusLogBLF = lambda path, **_options: can.BLFWriter(path)
    try:
        yield
    finally:
        recorder.TraceWriter, recorder.BusLogBLF = saved


def whole_runs(runs: int) -> None:
    """Whole fast paper runs with files, the recorder now and before, and without files, in
    alternation."""
    from hil.runner.run import RunOptions, run_bench

    got: dict[str, list[float]] = {"now": [], "before": [], "no files": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(runs + 1):
            for kind in got:
                out = None if kind == "no files" else Path(tmp) / f"{kind}-{i}"
                with recorder_before() if kind == "before" else contextlib.nullcontext():
                    start = time.process_time()
                    run_bench(RunOptions(controller="kf", deadband_lbf=1.25, seed=i,
                                         out_dir=out))
                    if i:  # the first round warms up
                        got[kind].append(time.process_time() - start)
    now, before, bare = (statistics.median(got[k]) for k in got)
    ratio = statistics.median(b / n for n, b in zip(got["now"], got["before"], strict=True))
    print(f"whole fast paper run_bench, CPU (median of {runs}): files written now "
          f"{now * 1e3:.0f} ms ({315 / now:,.0f}x real time), with the recorder before "
          f"{before * 1e3:.0f} ms ({315 / before:,.0f}x), before / now {ratio:.2f}x; "
          f"no files {bare * 1e3:.0f} ms ({315 / bare:,.0f}x)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--repeat", type=int, default=10, help="the paper run's rows, N times")
    parser.add_argument("--runs", type=int, default=0,
                        help="whole paper runs, now against the recorder before")
    parser.add_argument("--flush-every", type=int, default=5000,
                        help="rows between flushes (a fast run writes about 10,000 a second)")
    args = parser.parse_args()
    print(describe())
    rows = paper_rows() * args.repeat
    print(f"{len(rows):,} rows of the paper run (x{args.repeat}), flushed every "
          f"{args.flush_every:,}")
    kinds = {"csv": "csv.writer row a sample (before)",
             "realtime": f"TraceWriter, {TRACE_BATCH_ROWS}-row batches (real time)",
             "fast": f"TraceWriter, {FAST_TRACE_BATCH_ROWS}-row batches (fast)"}
    got: dict[str, list[float]] = {kind: [] for kind in kinds}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for kind in got:  # warm-up
            one(kind, rows, folder / f"{kind}.csv", args.flush_every)
        for _ in range(args.rounds):  # interleaved, so all see the same load
            for kind in got:
                got[kind].append(one(kind, rows, folder / f"{kind}.csv", args.flush_every))
        reference = (folder / "csv.csv").read_bytes()
        same = all((folder / f"{kind}.csv").read_bytes() == reference for kind in kinds)
    for kind, label in kinds.items():
        per_row = statistics.median(got[kind]) / len(rows) * 1e6
        ratio = statistics.median(c / w for c, w in zip(got["csv"], got[kind], strict=True))
        print(f"{label:42s} {per_row:6.2f} us CPU a row (median of {args.rounds}), "
              f"before / this {ratio:.2f}x")
    print(f"files byte-identical to the csv.writer's: {same}")
    if args.runs:
        whole_runs(args.runs)
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
