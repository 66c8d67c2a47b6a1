"""The live checks: every check judged on the record so far, off the loop's thread.

The rows already copied from the source's builder are kept as numpy columns
(:class:`RowColumns`), so each evaluation converts only the rows that are new; the record is the
builder's own (:meth:`RecordBuilder.build_from <hil.checks.builder.RecordBuilder.build_from>`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from hil.checks import Measurement, Outcome
from hil.checks.builder import COLUMNS, RecordBuilder
from hil.recorded import judge_record


class RowColumns:
    """The rows copied so far as numpy columns; grows by the new rows only."""

    def __init__(self) -> None:
        self.rows_id: int | None = None
        self.n = 0
        self.data = np.empty((0, len(COLUMNS)))

    def update(self, rows: list) -> np.ndarray:
        """The first ``len(rows)`` rows (a new list starts over), one column per name."""
        if id(rows) != self.rows_id:
            self.rows_id, self.n, self.data = id(rows), 0, np.empty((1024, len(COLUMNS)))
        end = len(rows)
        if end > self.n:
            new = np.asarray(rows[self.n:end], dtype=float)
            if end > self.data.shape[0]:
                grown = np.empty((max(end, 2 * self.data.shape[0]), len(COLUMNS)))
                grown[: self.n] = self.data[: self.n]
                self.data = grown
            self.data[self.n:end] = new
            self.n = end
        return self.data[: self.n]


def judge_so_far(
    builder: RecordBuilder,
    columns: np.ndarray,
    limits: Mapping[str, float],
    *,
    rejected: Mapping[str, int],
    has_true_force: bool,
) -> list[Measurement]:
    """Every check of the rows in ``columns`` (at least one), as
    :func:`hil.recorded.judge_record` judges a finished run; a record no check can judge yet
    gives one ``info`` line saying why."""
    record = builder.build_from(columns)
    try:
        return judge_record(record, limits, rejected=rejected, has_true_force=has_true_force)
    except Exception as error:  # a partial record a check cannot judge yet
        return [Measurement("dashboard", math.nan, "", None, Outcome.INFO,
                            detail=f"checks not available yet: {error}")]
