"""The bench's reaction times in bounded memory: one per ValveCmd in a real-time run.

The loop appends the time from a command's arrival to the plant having it (``LoopResult
.reaction_s``); the report gives its p99 and ``bench/bench_loop.py`` its p50 and p99. A week
at 10 Hz is six million replies, which a list held as some 200 MB of floats for two figures.
:class:`ReactionTimes` keeps every value up to :data:`EXACT_MAX` (an ordinary run: its figures
are ``np.percentile``'s of every value, exactly as before), and beyond that folds them into a
log-spaced histogram whose bins are 0.2 % wide: a percentile within 0.1 % of the exact one,
the smallest and largest exact, in about 100 kB however long the run.
"""

from __future__ import annotations

import math
from array import array

#: Values kept one by one (8 bytes each): more than an hour and a half of replies at 10 Hz.
EXACT_MAX = 1 << 16
#: Past :data:`EXACT_MAX`, values wait here before they are folded into the histogram.
_CHUNK = 4096
#: The histogram's range, s: below it one underflow bin, above it one overflow bin (the
#: extremes themselves are kept exactly).
_LOW_S, _HIGH_S = 1e-7, 1e4
_RATIO = 1.002
_LOG_RATIO = math.log(_RATIO)
_BINS = math.ceil(math.log(_HIGH_S / _LOW_S) / _LOG_RATIO)


class ReactionTimes:
    """Reaction times in seconds: ``append`` one, ``len``, ``percentile(q)`` as numpy's
    (linear interpolation), exact up to :data:`EXACT_MAX` values."""

    __slots__ = ("_counts", "_max", "_min", "_n", "_values")

    def __init__(self) -> None:
        self._values = array("d")
        self._counts = None  # the histogram, once there are more than EXACT_MAX values
        self._n = 0  # values folded into the histogram
        self._min = math.inf
        self._max = -math.inf

    def append(self, value_s: float) -> None:
        values = self._values
        values.append(value_s)
        if len(values) > (_CHUNK if self._counts is not None else EXACT_MAX):
            self._fold()

    def __len__(self) -> int:
        return self._n + len(self._values)

    @property
    def exact(self) -> bool:
        """Whether every value is still held (the figures are numpy's of all of them)."""
        return self._counts is None

    def _fold(self) -> None:
        import numpy as np

        if self._counts is None:
            self._counts = np.zeros(_BINS + 2, dtype=np.int64)
        values = np.frombuffer(self._values, dtype=np.float64)
        self._min = min(self._min, float(values.min()))
        self._max = max(self._max, float(values.max()))
        with np.errstate(divide="ignore", invalid="ignore"):
            index = np.floor(np.log(values / _LOW_S) / _LOG_RATIO) + 1
        index = np.where(values < _LOW_S, 0, index)
        index = np.where(~np.isfinite(index) | (index > _BINS), _BINS + 1, index)
        self._counts += np.bincount(index.astype(np.int64), minlength=_BINS + 2)
        self._n += len(values)
        self._values = array("d")

    def _at(self, rank: int) -> float:
        """The histogram's value at 0-based ``rank``: its bin's geometric middle."""
        import numpy as np

        k = int(np.searchsorted(np.cumsum(self._counts), rank, side="right"))
        if k == 0:
            return self._min
        if k > _BINS:
            return self._max
        middle = _LOW_S * _RATIO ** (k - 0.5)
        return min(max(middle, self._min), self._max)

    def percentile(self, q: float) -> float:
        """The ``q``-th percentile, 0 to 100, as ``np.percentile`` interpolates it.

        Raises:
            ValueError: with no value.
        """
        import numpy as np

        if self._counts is None:
            if not self._values:
                raise ValueError("no reaction times")
            return float(np.percentile(np.frombuffer(self._values, dtype=np.float64), q))
        if self._values:
            self._fold()
        position = q / 100.0 * (self._n - 1)
        low = math.floor(position)
        if q >= 100:
            return self._max
        if q <= 0:
            return self._min
        a, b = self._at(low), self._at(min(low + 1, self._n - 1))
        return a + (position - low) * (b - a)
