"""The eval result store: what it reads back, and that a file it cannot read is a
result to make again, never a crash."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hclt_cli.eval.results import FrameTiming, SequenceResult, read_result, result_paths, timeline_path, write_result
from hclt_cli.geometry import Box

BOXES = (Box(1, 2, 30, 40), Box(3, 4, 30, 40), Box(5, 6, 31, 41))


def stored(tmp_path: Path) -> SequenceResult:
    result = SequenceResult(BOXES, np.array([1.0, 0.9, 0.8]), np.array([0.01, 0.02, 0.01]),
                            np.array([0.0, 0.033, 0.066]))
    write_result(tmp_path, "otb", "hclt:vittrack", "Girl", result)
    return result


def test_a_stored_result_reads_back(tmp_path: Path) -> None:
    stored(tmp_path)
    back = read_result(tmp_path, "otb", "hclt:vittrack", "Girl")
    assert back is not None and back.boxes == BOXES
    assert back.scores.tolist() == pytest.approx([1.0, 0.9, 0.8])


@pytest.mark.parametrize("which, text", [
    ("boxes", "garbage,not,numbers\n"),
    ("boxes", "1,2,3\n4,5,6\n7,8,9\n"),  # three columns, not five
    ("times", "0.1,0.2\n"),  # one row of times for three boxes
    ("times", "\x00\xff\xfe binary\n"),
])
def test_an_unreadable_stored_result_is_none_so_it_is_run_again(tmp_path: Path, which: str, text: str) -> None:
    stored(tmp_path)
    boxes_path, time_path = result_paths(tmp_path, "otb", "hclt:vittrack", "Girl")
    (boxes_path if which == "boxes" else time_path).write_text(text)
    assert read_result(tmp_path, "otb", "hclt:vittrack", "Girl") is None


def test_a_realtime_timeline_reads_back_and_a_broken_one_is_run_again(tmp_path: Path) -> None:
    timeline = (FrameTiming(0, 0.0, 0, 20.0, 20.0), FrameTiming(1, 16.667, 0, 0.0, 20.0),
                FrameTiming(2, 33.333, 2, 5.0, 38.333))
    result = SequenceResult(BOXES, np.ones(3), np.zeros(3), np.zeros(3), timeline=timeline)
    write_result(tmp_path, "otb", "lightfc", "Girl", result)
    back = read_result(tmp_path, "otb", "lightfc", "Girl")
    assert back is not None and back.timeline == timeline
    assert (back.processed, back.missed) == (2, 1)
    path = timeline_path(tmp_path, "otb", "lightfc", "Girl")
    path.write_text("\n".join(path.read_text().splitlines()[:-1]) + "\n")  # a row short
    assert read_result(tmp_path, "otb", "lightfc", "Girl") is None
