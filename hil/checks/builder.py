"""Builds a :class:`RunRecord` row by row while a run goes (or from a recorded trace).

The rows are kept in columns, not as Python objects: one typed numpy array per
:class:`~hil.trace.TraceRow` field (float64, bool for :data:`BOOL_COLUMNS`), in chunks of
:data:`CHUNK_ROWS`. A row costs 110 bytes there (about 3.8 MB per simulated hour at 10 Hz) where a
tuple of boxed floats cost over 500, and no chunk is copied to grow. On the way, the newest rows
wait as tuples (at most :data:`_BATCH_ROWS`, one ``list.append`` each: the loop's cost per
sample stays what it was) and then as float blocks, so that no single call converts more than a
small batch (a real-time loop must not stall on it). ``builder.rows`` is still read by name and
index (:class:`RowView`), and :meth:`RecordBuilder.build` hands the record the very arrays it
merged (no second copy).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from itertools import chain

import numpy as np

from hil.checks.record import RunRecord
from hil.protocol.timing import WATCHDOG_S
from hil.trace import BOOL_COLUMNS, COLUMNS, TraceRow

__all__ = ["BOOL_COLUMNS", "CHUNK_ROWS", "COLUMNS", "RecordBuilder", "RowView", "TraceRow"]

#: Gaps between the bench's LoadCells kept one by one from this long (half the watchdog): in a
#: healthy run there are none, so the list stays short; :data:`GAP_NOTES_MAX` bounds it.
GAP_NOTE_S = WATCHDOG_S / 2
GAP_NOTES_MAX = 1000
#: Rows per typed chunk (7 minutes at 10 Hz, 4 s at 1 kHz).
CHUNK_ROWS = 4096
#: Rows that wait as tuples before they become one float block (about 0.1 ms to convert).
_BATCH_ROWS = 256
_BATCHES_PER_CHUNK = CHUNK_ROWS // _BATCH_ROWS
_DTYPES = tuple(np.dtype(bool) if name in BOOL_COLUMNS else np.dtype(float) for name in COLUMNS)
_NCOLS = len(COLUMNS)
_tuple_new = tuple.__new__
_chain = chain.from_iterable


class RowView:
    """``builder.rows``: the rows so far as a read-only sequence. An index gives a
    :class:`~hil.trace.TraceRow`; a slice gives a 2-D float array (one column per
    :data:`COLUMNS` name, booleans as 0/1), as ``np.asarray`` of a list of rows did."""

    def __init__(self, builder: RecordBuilder):
        self._builder = builder

    def __len__(self) -> int:
        return self._builder.samples

    def __getitem__(self, index):
        if isinstance(index, slice):
            start, stop, step = index.indices(len(self))
            data = self._builder.array(start, max(start, stop))
            return data if step == 1 else data[::step]
        n = len(self)
        i = index + n if index < 0 else index
        if not 0 <= i < n:
            raise IndexError(f"row {index} of {n}")
        values = self._builder.array(i, i + 1)[0]
        return _tuple_new(TraceRow, (bool(v) if dtype.kind == "b" else float(v)
                                     for v, dtype in zip(values, _DTYPES, strict=True)))

    def __iter__(self) -> Iterator[TraceRow]:
        for i in range(len(self)):
            yield self[i]

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        data = self._builder.array(0, len(self))
        return data if dtype is None else data.astype(dtype, copy=False)



class RecordBuilder:
    """Collects rows and events; :meth:`build` returns the :class:`RunRecord`.

    Args:
        clock: ``"fast"`` (simulated) or ``"realtime"``.
        sample_period_s: the load cell's period.
        initial_cylinder_air_kg: the supply at the start.
        initial_buoyancy_lbf: the chamber's buoyancy at the start.

    One thread adds rows (the loop's); others may read them meanwhile (a dashboard): what they
    read is a consistent prefix, taken from one reference the writer swaps whole.
    """

    def __init__(
        self,
        clock: str,
        sample_period_s: float,
        initial_cylinder_air_kg: float,
        initial_buoyancy_lbf: float,
    ):
        self.clock = clock
        self.sample_period_s = sample_period_s
        self.initial_cylinder_air_kg = initial_cylinder_air_kg
        self.initial_buoyancy_lbf = initial_buoyancy_lbf
        #: The rows so far, by index (a TraceRow) or slice (a float array).
        self.rows = RowView(self)
        self._pending: list[TraceRow] = []
        # Everything a reader needs, swapped whole by the writer: (rows in typed chunks, their
        # lengths, per field its typed chunks, the float blocks, rows in them, the tuples).
        self._state: tuple = (0, (), tuple(() for _ in COLUMNS), (), 0, self._pending)
        self.valve_events: list[tuple[float, bool, bool]] = []
        self.heartbeats: list[float] = []
        self.counter_mismatches = 0
        #: Frames on the bench's own IDs it did not send, by frame name; None: not known (a
        #: record written before they were counted).
        self.foreign_frames: dict[str, int] | None = {}
        #: ValveCmds that answered no LoadCell, by kind (hil.runner.pairing); None: not known.
        self.unsolicited_commands: dict[str, int] | None = {}
        #: Indices into ``valve_events`` of the events unsolicited commands made.
        self.unsolicited_events: list[int] = []
        self.controller_failures: list[tuple[float, str]] = []
        self.final_cylinder_air_kg = initial_cylinder_air_kg
        #: The run's fault windows (hil.faults.FaultWindow).
        self.faults: tuple = ()
        #: Sample times of the controller's watchdog closes.
        self.watchdog_closes: list[float] = []
        #: The bench's LoadCell gaps (wall clock): the longest, at which sample, the long ones.
        self.loadcell_gap_max_s = math.nan
        self.loadcell_gap_at_s = math.nan
        self.loadcell_gaps: list[tuple[float, float]] = []
        self._last_send: tuple[int, float, float] | None = None  # (k, t_s, wall clock)

    def loadcell_sent(self, k: int, t_s: float, wall_s: float) -> None:
        """Sample ``k``'s LoadCell left the bench at ``wall_s``. The wall-clock gap since the
        last one that left is one the controller's watchdog saw, unless a fault kept the
        samples between them off the wire for as long as the watchdog or more: then the silence
        was meant (and ``safety.watchdog_close_s`` judges the close). A meant silence shorter
        than the watchdog that a stall stretched past it is a gap like any other."""
        # Once a sample in the loop: the common case (the next sample, no new longest gap, none
        # to note) is settled here without a call.
        last = self._last_send
        self._last_send = (k, t_s, wall_s)
        if last is not None and (last[0] == k - 1 or t_s - last[1] < WATCHDOG_S):
            gap_s = wall_s - last[2]
            if not (gap_s <= self.loadcell_gap_max_s and gap_s < GAP_NOTE_S):
                self._gap(t_s, gap_s)

    def loadcell_stream_ended(self, t_s: float, wall_s: float) -> None:
        """The run is over at ``wall_s``: the time since the last LoadCell left is a gap too (a
        stall inside the last send, before the controller's clock read it, has no next frame to
        show it); ``t_s`` is the run's end."""
        last = self._last_send
        if last is not None and t_s - last[1] < WATCHDOG_S:
            self._gap(t_s, wall_s - last[2])

    def _gap(self, t_s: float, gap_s: float) -> None:
        if not gap_s <= self.loadcell_gap_max_s:  # NaN before the first gap
            self.loadcell_gap_max_s, self.loadcell_gap_at_s = gap_s, t_s
        if gap_s >= GAP_NOTE_S and len(self.loadcell_gaps) < GAP_NOTES_MAX:
            self.loadcell_gaps.append((t_s, gap_s))

    @property
    def samples(self) -> int:
        """Rows so far."""
        sealed, _, _, _, blocked, pending = self._state
        return sealed + blocked + len(pending)

    def add_row(self, row: TraceRow) -> None:
        """One sample (the loop calls this once per sample)."""
        pending = self._pending
        pending.append(row)
        if len(pending) >= _BATCH_ROWS:
            self._to_block()

    def extend(self, rows: Iterable[TraceRow]) -> None:
        """Many samples (a recorded trace)."""
        for row in rows:
            self.add_row(row)

    def _to_block(self) -> None:
        """The waiting tuples become one float block; every CHUNK_ROWS, typed chunks."""
        sealed, lengths, chunks, blocks, blocked, pending = self._state
        if pending:
            blocks = (*blocks, np.fromiter(_chain(pending), dtype=float,
                                           count=len(pending) * _NCOLS).reshape(-1, _NCOLS))
            blocked += len(pending)
        self._pending = []
        if len(blocks) >= _BATCHES_PER_CHUNK:
            sealed, lengths, chunks = self._typed(sealed, lengths, chunks, blocks, blocked)
            blocks, blocked = (), 0
        self._state = (sealed, lengths, chunks, blocks, blocked, self._pending)

    @staticmethod
    def _typed(sealed, lengths, chunks, blocks, blocked):
        data = np.concatenate(blocks) if len(blocks) > 1 else blocks[0]
        chunks = tuple((*per_field, data[:, j].astype(dtype))
                       for j, (per_field, dtype) in enumerate(zip(chunks, _DTYPES, strict=True)))
        return sealed + blocked, (*lengths, blocked), chunks

    def _merge(self) -> None:
        """Every row into typed columns, one array per field."""
        self._to_block()
        sealed, lengths, chunks, blocks, blocked, _ = self._state
        if blocks:
            sealed, lengths, chunks = self._typed(sealed, lengths, chunks, blocks, blocked)
        if len(lengths) > 1:
            chunks = tuple((np.concatenate(per_field),) for per_field in chunks)
            lengths = (sealed,)
        self._state = (sealed, lengths, chunks, (), 0, self._pending)

    def column(self, name: str) -> np.ndarray:
        """One field's values so far, typed (a new array)."""
        j = COLUMNS.index(name)
        return self.array()[:, j].astype(_DTYPES[j])

    def array(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Rows ``start:stop`` as a 2-D float array, one column per :data:`COLUMNS` name."""
        sealed, lengths, chunks, blocks, blocked, pending = self._state
        waiting = len(pending)  # appended to meanwhile by the writer: read this many
        total = sealed + blocked + waiting
        stop = total if stop is None else min(stop, total)
        out = np.empty((max(stop - start, 0), _NCOLS))
        offset = 0
        for c, length in enumerate(lengths):
            lo, hi = max(start, offset), min(stop, offset + length)
            if lo < hi:
                for j in range(_NCOLS):
                    out[lo - start:hi - start, j] = chunks[j][c][lo - offset:hi - offset]
            offset += length
        for block in blocks:
            lo, hi = max(start, offset), min(stop, offset + block.shape[0])
            if lo < hi:
                out[lo - start:hi - start] = block[lo - offset:hi - offset]
            offset += block.shape[0]
        lo, hi = max(start, offset), min(stop, offset + waiting)
        if lo < hi:
            out[lo - start:hi - start] = np.array(pending[lo - offset:hi - offset], dtype=float)
        return out

    def build(self, duration_s: float | None = None) -> RunRecord:
        """The record of what was collected so far (its arrays are the builder's own, merged:
        neither side writes them again)."""
        self._merge()
        sealed, _, chunks, _, _, _ = self._state
        columns = {
            name: per_field[0] if per_field else np.empty(0, dtype=dtype)
            for name, per_field, dtype in zip(COLUMNS, chunks, _DTYPES, strict=True)
        }
        if duration_s is None:
            duration_s = (
                float(columns["t_s"][-1]) + self.sample_period_s if sealed else 0.0
            )
        return self._record(columns, duration_s, self.final_cylinder_air_kg)

    def build_from(self, data: np.ndarray) -> RunRecord:
        """The record of the first ``len(data)`` rows, given already converted to floats (one
        column per :data:`COLUMNS` name), while the run may still go: a live view converts
        only its new rows. Until the run ends the final air is the last row's."""
        columns = {
            name: data[:, i].astype(bool) if name in BOOL_COLUMNS else data[:, i].copy()
            for i, name in enumerate(COLUMNS)
        }
        n = data.shape[0]
        duration_s = float(data[-1, 0]) + self.sample_period_s if n else 0.0
        air = COLUMNS.index("cylinder_air_kg")
        final_air_kg = float(data[-1, air]) if n else self.initial_cylinder_air_kg
        return self._record(columns, duration_s, final_air_kg)

    def _record(
        self, columns: dict[str, np.ndarray], duration_s: float, final_air_kg: float
    ) -> RunRecord:
        # The events copied once: a running loop may append to them meanwhile.
        events = list(self.valve_events)
        unsolicited = np.zeros(len(events), dtype=bool)
        marked = [i for i in list(self.unsolicited_events) if 0 <= i < len(events)]
        unsolicited[marked] = True
        return RunRecord(
            clock=self.clock,
            sample_period_s=self.sample_period_s,
            duration_s=duration_s,
            **columns,
            valve_t_s=np.asarray([e[0] for e in events], dtype=float),
            valve_fill=np.asarray([e[1] for e in events], dtype=bool),
            valve_vent=np.asarray([e[2] for e in events], dtype=bool),
            valve_unsolicited=unsolicited,
            heartbeat_t_s=np.asarray(list(self.heartbeats), dtype=float),
            initial_cylinder_air_kg=self.initial_cylinder_air_kg,
            final_cylinder_air_kg=final_air_kg,
            initial_buoyancy_lbf=self.initial_buoyancy_lbf,
            counter_mismatches=self.counter_mismatches,
            foreign_frames=None if self.foreign_frames is None else dict(self.foreign_frames),
            unsolicited_commands=None if self.unsolicited_commands is None
            else dict(self.unsolicited_commands),
            controller_failures=list(self.controller_failures),
            faults=tuple(self.faults),
            watchdog_close_t_s=np.asarray(list(self.watchdog_closes), dtype=float),
            loadcell_gap_max_s=self.loadcell_gap_max_s,
            loadcell_gap_at_s=self.loadcell_gap_at_s,
            loadcell_gaps=tuple(self.loadcell_gaps),
        )
