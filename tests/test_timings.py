"""Per-frame timings in bounded memory: exact while a run is short, within 1 % after."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hclt_cli.timings import EXACT_VALUES, Timings


def test_a_short_run_is_exact():
    values = np.random.default_rng(0).lognormal(1.0, 0.5, 500)
    t = Timings(values)
    assert t.exact and len(t) == 500
    assert t.total == pytest.approx(values.sum())
    for q in (50, 95, 99):
        assert t.percentile(q) == pytest.approx(np.percentile(values, q))
    assert t.summary()["mean"] == pytest.approx(values.mean())


def test_a_long_run_keeps_a_fixed_number_of_values_and_quantiles_within_one_percent():
    rng = np.random.default_rng(1)
    values = np.concatenate([rng.lognormal(1.5, 0.4, 60_000), np.zeros(5_000)])  # idle stages count as 0
    rng.shuffle(values)
    t = Timings()
    for v in values:
        t.append(float(v))
    assert len(t) == len(values) and not t.exact
    assert len(list(t)) == EXACT_VALUES  # the memory a day-long run holds
    assert t.total == pytest.approx(values.sum())
    for q in (50, 95, 99):
        assert t.percentile(q) == pytest.approx(np.percentile(values, q), rel=0.01)
    assert t.percentile(1) == 0.0
    assert t.percentile(100) == pytest.approx(values.max())


def test_keep_all_keeps_every_value_for_a_measurement_run():
    t = Timings(range(EXACT_VALUES + 10), keep_all=True)
    assert t.exact and t[-1:] == [EXACT_VALUES + 9]


def test_an_empty_run_reports_nothing():
    assert all(math.isnan(v) for v in Timings().summary().values())


def test_a_run_reaches_its_footprint_when_its_timings_are_made():
    """A tracker on a board should not creep up in memory over its first frames: the
    exact values' buffer is reserved whole, so appending allocates nothing."""
    import tracemalloc

    tracemalloc.start()
    try:
        t = Timings()
        before = tracemalloc.get_traced_memory()[0]
        for k in range(EXACT_VALUES - 1):
            t.append(float(k % 7))
        grown = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert grown < 2_000, f"{grown} bytes allocated by {EXACT_VALUES - 1} appends"
    assert t.exact and t.percentile(50) == 3.0
