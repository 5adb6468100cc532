"""The baselines a budget must beat: the RD on a share of the frames, the box held or the
KCF between, and their names."""

from __future__ import annotations

import pytest

from hclt_cli.errors import ConfigError
from hclt_cli.geometry import Box
from hclt_cli.sparse import SparseName, SparseRD, is_sparse, parse_sparse_name
from tests.test_loop import Scripted, _frame


def test_names_parse_and_bad_ones_are_refused():
    assert parse_sparse_name("skip:lightfc[share=0.25]") == SparseName("skip", "lightfc", 0.25)
    assert parse_sparse_name("interleave:vittrack[share=1]") == SparseName("interleave", "vittrack", 1.0)
    assert is_sparse("skip:x[share=0.5]") and not is_sparse("hclt:x")
    for bad in ("skip:lightfc", "skip:[share=0.5]", "skip:lightfc[share=0]", "skip:lightfc[share=1.5]",
                "interleave:lightfc[rate=0.5]", "skip:lightfc[share=x]", "skip:lightfc[share=0.5"):
        with pytest.raises(ConfigError, match="bad tracker name"):
            parse_sparse_name(bad)


def _run(tracker: SparseRD, frames: int) -> list:
    tracker.init(_frame(), Box(100, 100, 20, 20))
    return [tracker.track(_frame()) for _ in range(frames)]


def test_skip_runs_the_rd_on_its_share_of_frames_and_holds_the_box_between():
    rd = Scripted("rd", offset=(2.0, 0.0))
    results = _run(SparseRD("skip:rd[share=0.25]", rd, 0.25), 12)
    assert [r.info["rd_frame"] for r in results] == [True, False, False, False] * 3
    assert len(rd.elapsed) == 3  # one RD call per RD frame, none between
    xs = [r.box.x for r in results]
    assert xs == [102.0] * 4 + [104.0] * 4 + [106.0] * 4  # moved on RD frames only


def test_interleave_runs_the_fd_between_and_retrains_it_at_each_rd_box():
    rd, fd = Scripted("rd", offset=(2.0, 0.0)), Scripted("fd", offset=(1.0, 0.0), score=0.5)
    results = _run(SparseRD("interleave:rd[share=0.5]", rd, 0.5, fd), 4)
    assert [r.info["rd_frame"] for r in results] == [True, False, True, False]
    assert [r.box.x for r in results] == [102.0, 103.0, 105.0, 106.0]
    assert [box.x for box, rate in fd.updates] == [102.0, 105.0] and all(rate == 1.0 for _, rate in fd.updates)
    assert results[0].score == 1.0 and results[1].score == 0.5  # each frame reports its detector's confidence
