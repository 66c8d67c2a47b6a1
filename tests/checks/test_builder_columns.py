"""The record builder keeps rows in typed columns: the same record as rows of tuples gave, read
by name and index as before, in a fraction of the memory."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest

from hil.checks.builder import CHUNK_ROWS, RecordBuilder
from hil.trace import BOOL_COLUMNS, COLUMNS, TraceRow


def _rows(n: int, seed: int = 0) -> list[TraceRow]:
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(n):
        cells = [bool(rng.random() < 0.5) if name in BOOL_COLUMNS else float(rng.normal())
                 for name in COLUMNS]
        cells[0] = k * 0.1
        if k % 7 == 0:
            cells[COLUMNS.index("latency_s")] = math.nan
        rows.append(TraceRow(*cells))
    return rows


def _same(a: TraceRow, b: TraceRow) -> bool:
    """Equal field by field, NaN equal to NaN (a NaN read back is not the same object)."""
    return [type(x) for x in a] == [type(x) for x in b] and np.array_equal(
        np.asarray(a, dtype=float), np.asarray(b, dtype=float), equal_nan=True)


def _reference(rows: list[TraceRow]) -> dict[str, np.ndarray]:
    """What the builder gave when it held a list of rows."""
    data = list(zip(*rows, strict=True))
    return {name: np.asarray(values, dtype=bool if name in BOOL_COLUMNS else float)
            for name, values in zip(COLUMNS, data, strict=True)}


@pytest.mark.parametrize("n", [0, 1, 255, 256, CHUNK_ROWS, CHUNK_ROWS + 300, 3 * CHUNK_ROWS + 7])
def test_the_record_is_the_one_rows_of_tuples_gave(n):
    rows = _rows(n)
    builder = RecordBuilder("fast", 0.1, 2.0, 30.0)
    builder.extend(rows)
    record = builder.build()
    for name, expected in _reference(rows).items() if rows else ():
        got = getattr(record, name)
        assert got.dtype == expected.dtype, name
        np.testing.assert_array_equal(got, expected, err_msg=name)
    assert record.samples == n
    assert record.duration_s == pytest.approx(rows[-1].t_s + 0.1 if rows else 0.0)


def test_rows_read_by_index_and_slice_while_the_run_goes_on():
    rows = _rows(CHUNK_ROWS + 600, seed=1)
    builder = RecordBuilder("realtime", 0.001, 2.0, 30.0)
    for k, row in enumerate(rows):
        builder.add_row(row)
        if k in (0, 255, 256, 1000, CHUNK_ROWS - 1, CHUNK_ROWS, CHUNK_ROWS + 599):
            assert len(builder.rows) == k + 1
            assert _same(builder.rows[-1], row) and _same(builder.rows[k // 2], rows[k // 2])
            assert type(builder.rows[-1]) is TraceRow
            window = np.asarray(builder.rows[-50:], dtype=float)
            np.testing.assert_array_equal(window, np.asarray(rows[max(0, k - 49):k + 1],
                                                             dtype=float))
    # A record built midway shares nothing the builder writes later.
    half = builder.build()
    builder.add_row(rows[0])
    assert half.samples == len(rows) and len(builder.rows) == len(rows) + 1
    assert all(_same(a, b) for a, b in zip(list(builder.rows)[:len(rows)], rows, strict=True))
    np.testing.assert_array_equal(builder.column("fill"),
                                  [r.fill for r in rows] + [rows[0].fill])


def test_an_hour_at_10hz_holds_under_5_mb():
    """36,000 rows: 91 bytes each in columns. As a list of TraceRow tuples they held about
    16 MB (a tuple and a boxed float per cell)."""
    rows = 36_000
    row = _rows(1)[0]
    tracemalloc.start()
    try:
        builder = RecordBuilder("fast", 0.1, 2.0, 30.0)
        for k in range(rows):
            # A new float per cell, as the loop makes them (not one shared object).
            builder.add_row(row._replace(t_s=k * 0.1, force_true_lbf=k * 1e-3,
                                         force_measured_lbf=k * 2e-3, cylinder_air_kg=2.0 - k))
        record = builder.build()
        held, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert record.samples == rows
    assert held < 5 * 1024 * 1024, held
    assert peak < 10 * 1024 * 1024, peak
