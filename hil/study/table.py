"""The results table a study streams to: one JSON line per finished case, so an interrupted
study keeps every case that finished, and ``--resume`` runs only the rest.

The first line is a header naming the study it belongs to (scenario, duration, root seed,
uncertainty, limits, and the SHA-256 of the scenario file, plant profile, DBC and mapping with
the code's version: whatever decides a case's draw and result, :mod:`hil.study.identity`);
every other line is one case's row (:func:`result_row`), appended and flushed to the disk as
the case finishes. Resuming refuses a table of another study, and drops a last line cut short
by a kill. The number of draws, controllers and deadbands may grow on resume: the rows already
there are kept and reused.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hil.errors import ConfigError
from hil.study.engine import CaseResult, StudyCase
from hil.study.identity import difference

TABLE_SCHEMA = "vbs-hil/study-table/1"

#: Figures carried into a row at its top level, as ``hil sweep --json`` always had them.
KEY_CHECKS = (
    "stability.limit_cycle_segments",
    "stability.max_overshoot_lbf",
    "stability.rms_error_lbf",
    "valves.max_opens_per_min",
    "gas.waste_ratio",
)


def result_row(result: CaseResult) -> dict[str, Any]:
    """A case's row: what ``hil sweep --json`` lists per case and the table holds per line."""
    case = result.case
    return {
        "key": case.key, "controller": case.controller, "deadband_lbf": case.deadband_lbf,
        "draw": case.draw, "seed": case.seed, "parameters": dict(case.parameters),
        "verdict": result.verdict, "failed": list(result.failed),
        "openings": result.openings, "wall_s": result.wall_s,
        **{name: result.values.get(name) for name in KEY_CHECKS},
        "checks": dict(result.values), "error": result.error,
        "scenario": case.scenario, "duration_s": case.duration_s,
        "command": case.command(),
    }


def row_result(row: Mapping[str, Any]) -> CaseResult:
    """The :class:`CaseResult` a row was made from (for a resumed study)."""
    case = StudyCase(row["scenario"], row["controller"], float(row["deadband_lbf"]),
                     int(row["seed"]), dict(row["parameters"]), row["duration_s"],
                     int(row["draw"]))
    return CaseResult(case, row["verdict"], tuple(row["failed"]), dict(row["checks"]),
                      int(row["openings"]), float(row["wall_s"]), row.get("error"))


class ResultsTable:
    """A JSON-lines results table at ``path`` for the study described by ``study``.

    Args:
        path: the table file (``.jsonl``).
        study: the study's identity (a JSON-able dict); a resumed table must have the same.
        resume: continue an existing table; without it an existing non-empty table is
            refused rather than overwritten.
    """

    def __init__(self, path: str | Path, study: Mapping[str, Any], *, resume: bool = False):
        self.path = Path(path)
        self.study = json.loads(json.dumps(dict(study)))  # what a reader gets back
        self.rows: dict[str, dict[str, Any]] = {}
        if self.path.suffix != ".jsonl":
            raise ConfigError(f"got {self.path.name!r}; expected a .jsonl file (one JSON row "
                              "per case)", source=str(self.path), field="--table")
        exists = self.path.exists() and self.path.stat().st_size > 0
        if exists and not resume:
            raise ConfigError("exists; pass --resume to continue that study, or name a new "
                              "file (finished cases are never overwritten)",
                              source=str(self.path), field="--table")
        if resume and exists:
            self._read()
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("w", encoding="utf-8") as out:
                out.write(json.dumps({"schema": TABLE_SCHEMA, "study": self.study}) + "\n")
        self._out = self.path.open("a", encoding="utf-8")

    def _read(self) -> None:
        source = str(self.path)
        with self.path.open("rb") as f:
            data = f.read()
        lines = data.split(b"\n")
        good = len(data) if data.endswith(b"\n") else len(data) - len(lines[-1])
        try:
            header = json.loads(lines[0])
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise ConfigError("line 1 is not a study table header", source=source) from None
        if not isinstance(header, dict) or header.get("schema") != TABLE_SCHEMA:
            raise ConfigError(f"line 1: expected a header with schema {TABLE_SCHEMA!r}",
                              source=source)
        changed = difference(header.get("study") or {}, self.study)
        if changed is not None:
            raise ConfigError(
                f"was written by another study ({changed}); resume it with the same settings "
                "and files, or name a new table", source=source, field="--resume")
        for number, line in enumerate(lines[1:], start=2):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
                row_result(row)
            except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError,
                    ValueError):
                if number == len(lines) and not data.endswith(b"\n"):
                    break  # the line a kill cut short: that case runs again
                raise ConfigError(f"line {number} is not a case row", source=source) from None
            self.rows.setdefault(row["key"], row)
        if good != len(data):
            with self.path.open("r+b") as f:
                f.truncate(good)

    def finished(self) -> dict[str, CaseResult]:
        """The cases already in the table, by :attr:`StudyCase.key`."""
        return {key: row_result(row) for key, row in self.rows.items()}

    def append(self, result: CaseResult) -> None:
        """Add a finished case and put it on the disk before returning."""
        row = result_row(result)
        if row["key"] in self.rows:
            return
        self.rows[row["key"]] = row
        self._out.write(json.dumps(row, allow_nan=False) + "\n")
        self._out.flush()
        with contextlib.suppress(OSError):
            os.fsync(self._out.fileno())

    def close(self) -> None:
        self._out.close()

    def __enter__(self) -> ResultsTable:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
