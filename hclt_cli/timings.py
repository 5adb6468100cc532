"""Per-frame durations of one stage, kept in bounded memory.

A tracker can run for days; keeping every frame's time of every stage grows without end
(about half a kilobyte a frame over the stages a run reports). :class:`Timings` keeps
the count, sum, minimum and maximum exactly and the first :data:`EXACT_VALUES` values
themselves; past those, the values go into a histogram of log-spaced bins 1 % wide (the
kept ones too, once). Quantiles are exact while the run is that short (every evaluation
sequence and test run) and within 1 % of the true ones after; a short run pays nothing
for the histogram. The kept values' buffer is reserved whole when a :class:`Timings` is
made, so a long run's memory does not creep up over its first frames: a tracker on a board
should reach its footprint at start-up and stay there. A measurement run that needs every
value (``hclt profile``, whose length is bounded) asks for ``keep_all``.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Iterable, Iterator

import numpy as np

EXACT_VALUES = 10_000
"""Values kept as they are before the quantiles come from the histogram."""

_SMALLEST_MS = 1e-3
"""Values at or below this (a stage that did not run) count as zero."""
_RATIO = 1.01
_LOG_RATIO = math.log(_RATIO)
_BINS = math.ceil(math.log(1e9) / math.log(_RATIO))  # 1 µs to 1000 s


class Timings:
    """Durations in milliseconds, appended one per frame (see the module docstring)."""

    def __init__(self, values: Iterable[float] = (), *, keep_all: bool = False) -> None:
        self.keep_all = keep_all
        self.count = 0
        self.total = 0.0
        self.low = math.inf
        self.high = -math.inf
        self._zeros = 0
        self._bins = np.zeros(_BINS, np.int64)
        self._kept = array("d") if keep_all else array("d", bytes(8 * EXACT_VALUES))
        """Every value (``keep_all``), or a buffer of :data:`EXACT_VALUES` filled in order."""
        for value in values:
            self.append(value)

    def append(self, ms: float) -> None:
        self.count += 1
        self.total += ms
        self.low, self.high = min(self.low, ms), max(self.high, ms)
        if self.keep_all:
            self._kept.append(ms)
            return
        if self.count <= EXACT_VALUES:
            self._kept[self.count - 1] = ms
            return
        if self.count == EXACT_VALUES + 1:  # the first value past the kept ones
            for kept in self._kept:
                self._bin(kept)
        self._bin(ms)

    def _bin(self, ms: float) -> None:
        if ms <= _SMALLEST_MS:
            self._zeros += 1
        else:
            self._bins[min(int(math.log(ms / _SMALLEST_MS) / _LOG_RATIO), _BINS - 1)] += 1

    def __len__(self) -> int:
        return self.count

    def __iter__(self) -> Iterator[float]:
        """The kept values (all of them unless the run outgrew :data:`EXACT_VALUES`)."""
        return iter(self._filled())

    def __getitem__(self, index: slice) -> list[float]:
        return list(self._filled()[index])

    def _filled(self) -> array[float]:
        return self._kept if self.keep_all else self._kept[:min(self.count, EXACT_VALUES)]

    @property
    def exact(self) -> bool:
        """Whether every value is kept, so that quantiles are exact."""
        return self.keep_all or self.count <= EXACT_VALUES

    def percentile(self, q: float) -> float:
        """The ``q``-th percentile (0–100); NaN when empty."""
        if not self.count:
            return math.nan
        if self.exact:
            return float(np.percentile(np.frombuffer(self._filled(), np.float64), q))
        rank = q / 100.0 * (self.count - 1)
        if rank < self._zeros:
            return 0.0
        cumulative = self._zeros + np.cumsum(self._bins)
        index = int(np.searchsorted(cumulative, rank, side="right"))
        centre = _SMALLEST_MS * _RATIO ** (index + 0.5)
        return float(min(max(centre, self.low), self.high))

    def summary(self) -> dict[str, float]:
        """p50, p95, p99 and the mean (NaN when empty), as a report shows them."""
        if not self.count:
            return {"p50": math.nan, "p95": math.nan, "p99": math.nan, "mean": math.nan}
        return {"p50": self.percentile(50), "p95": self.percentile(95), "p99": self.percentile(99),
                "mean": self.total / self.count}
