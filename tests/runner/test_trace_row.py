"""The trace row is declared once: its fields are the record's columns and trace.csv's header."""

from __future__ import annotations

import csv
import dataclasses

import numpy as np

from hil.checks.builder import BOOL_COLUMNS as BUILDER_BOOL_COLUMNS
from hil.checks.builder import COLUMNS as BUILDER_COLUMNS
from hil.checks.record import RunRecord
from hil.recorded import read_trace
from hil.runner.run import RunOptions, run_bench
from hil.trace import BOOL_COLUMNS, COLUMNS, INDEX, TraceRow


def test_trace_row_fields_are_the_columns_and_the_csv_header(tmp_path):
    assert TraceRow._fields == COLUMNS == BUILDER_COLUMNS
    assert BOOL_COLUMNS == BUILDER_BOOL_COLUMNS == {"fill", "vent", "off_bottom",
                                                    "sensor_fault", "reading_invalid",
                                                    "loadcell_sent_ok"}
    assert [INDEX[name] for name in COLUMNS] == list(range(len(COLUMNS)))
    result = run_bench(RunOptions(controller="kf", deadband_lbf=2.5, duration_s=3.0,
                                  out_dir=tmp_path / "run"))
    with (tmp_path / "run" / "trace.csv").open(newline="") as handle:
        header = next(csv.reader(handle))
    assert tuple(header) == (*COLUMNS, "faults")  # the faults active at each sample
    # Every column is an array of the record, of the declared kind.
    fields = {f.name for f in dataclasses.fields(RunRecord)}
    assert set(COLUMNS) <= fields
    for name in COLUMNS:
        values = getattr(result.loop.record, name)
        assert values.dtype == (np.bool_ if name in BOOL_COLUMNS else np.float64), name
    # The file reads back as named rows equal to what the run recorded.
    rows = read_trace(tmp_path / "run" / "trace.csv")
    assert rows and all(isinstance(r, TraceRow) for r in rows)
    assert np.array_equal([r.force_true_lbf for r in rows], result.loop.record.force_true_lbf)
    assert [r.fill for r in rows] == result.loop.record.fill.tolist()


def test_with_reply_is_replace_of_the_reply_fields():
    row = TraceRow._make(float(i) for i in range(len(COLUMNS)))
    answered = row.with_reply(estimate_lbf=-1.5, fill=True, vent=False, latency_s=0.25)
    assert type(answered) is TraceRow
    assert answered == row._replace(estimate_lbf=-1.5, fill=True, vent=False, latency_s=0.25)
