"""Two tracks do not end on one object: a target's detection that walks onto another
target and looks like it is held, one that passes in front of it is not, and a lost
target does not come back on another's box. On painted frames (a red and a blue
target), then on the two shared sequences where it happened: yamaha's motorbike leaves
its image on the side where Girl's image begins."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from hclt_cli.eval.datasets import read_frame
from hclt_cli.geometry import Box
from hclt_cli.loop.quality import HistogramSimilarity
from hclt_cli.loop.rivals import OVERLAP, Rival, RivalCheck, overlap
from hclt_cli.params import QualityParams, load_profile
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.trackers import TrackerBuilder

RED, BLUE = (0, 0, 200), (200, 60, 0)
MINE = Box(20, 40, 40, 40)
THEIRS = Box(200, 40, 40, 40)


def _benchmark(name: str) -> ModuleType:
    path = Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _frame(*patches: tuple[Box, tuple[int, int, int]]) -> np.ndarray:
    frame = np.full((160, 320, 3), 90, np.uint8)
    for box, colour in patches:
        x1, y1, x2, y2 = (int(v) for v in box.xyxy())
        frame[y1:y2, x1:x2] = colour
    return frame


def _check() -> tuple[RivalCheck, HistogramSimilarity]:
    """Target "mine" is red; its rival, blue, holds THEIRS."""
    params = QualityParams()
    mine, theirs = HistogramSimilarity(params), HistogramSimilarity(params)
    mine.set_template(_frame((MINE, RED)), MINE)
    theirs.set_template(_frame((THEIRS, BLUE)), THEIRS)
    check = RivalCheck(mine)
    check.see([Rival(1, THEIRS, theirs.template)])
    return check, mine


def test_overlap_is_the_share_of_the_smaller_box():
    assert overlap(Box(0, 0, 10, 10), Box(0, 0, 100, 100)) == pytest.approx(1.0)
    assert overlap(Box(0, 0, 10, 10), Box(5, 0, 10, 10)) == pytest.approx(0.5)
    assert overlap(Box(0, 0, 10, 10), Box(20, 0, 10, 10)) == 0.0


def test_a_detection_that_walks_onto_the_rival_and_looks_like_it_is_held():
    check, mine = _check()
    frame = _frame((THEIRS, BLUE))  # red is gone; the detection found blue
    on_theirs = Box(195, 38, 48, 44)
    assert check.takes(frame, on_theirs, MINE, mine.similarity(frame, on_theirs))
    assert check.occupied(on_theirs)


def test_a_target_that_passes_in_front_of_the_rival_keeps_its_own_look_and_moves_on():
    check, mine = _check()
    in_front = Box(205, 40, 40, 40)
    frame = _frame((THEIRS, BLUE), (in_front, RED))  # red covers most of blue
    assert overlap(in_front, THEIRS) >= OVERLAP
    assert not check.takes(frame, in_front, MINE, mine.similarity(frame, in_front))


def test_boxes_that_overlapped_already_are_not_a_move_onto_the_rival():
    check, mine = _check()
    frame = _frame((THEIRS, BLUE))
    beside = Box(190, 40, 40, 40)
    assert not check.takes(frame, Box(198, 40, 40, 40), beside, mine.similarity(frame, beside))


def test_a_lost_target_s_return_onto_a_rival_s_box_is_refused_whatever_it_looks_like():
    check, _ = _check()
    proof = check.guarding(lambda frame, box: True)
    frame = _frame((THEIRS, BLUE))
    assert not proof(frame, Box(180, 20, 80, 80))  # a large box around the rival
    assert proof(frame, Box(40, 40, 40, 40))
    check.see([])
    assert proof(frame, Box(180, 20, 80, 80))  # alone, nothing is taken


def test_a_target_lost_from_inside_a_rival_may_come_back_there():
    """Targets nested by nature (a face inside its person): the face, lost while inside
    the person's box, may be found there again; one lost elsewhere may not."""
    check, _ = _check()
    proof = check.guarding(lambda frame, box: True)
    frame = _frame((THEIRS, BLUE))
    inside = Box(210, 50, 16, 16)
    check.lost_at(inside)
    assert not check.occupied(inside) and proof(frame, inside)
    check.found()
    check.lost_at(MINE)
    assert check.occupied(inside) and not proof(frame, inside)


def test_a_lone_target_has_no_rivals():
    check, mine = _check()
    check.see([])
    frame = _frame((THEIRS, BLUE))
    assert not check.takes(frame, THEIRS, MINE, mine.similarity(frame, THEIRS))
    assert not check.occupied(THEIRS)


@pytest.mark.slow
def test_a_target_leaving_its_image_beside_another_does_not_take_the_other(model_dir, data_root):
    """yamaha and Girl side by side: the motorbike leaves yamaha's image at its right
    edge, where Girl's image begins, and its track (the RD searching on past the edge)
    came to lie on Girl's box from frame 275 and stayed there, two tracks on one girl
    for the rest of the clip. The budget of 0.5 is the one where it did so for the
    longest."""
    bench = _benchmark("multi_target")
    shifted, side_by_side = bench.shifted, bench.side_by_side
    yamaha, girl = (bench.shared_sequence(data_root, name) for name in ("yamaha", "Girl"))
    frames = 330
    dx = read_frame(yamaha.frames[0]).shape[1]
    starts = [yamaha.init_box, shifted(girl.init_box, dx)]
    params = load_profile("pc").params({"switching.clock": "modelled", "recovery.worker": "inline",
                                        "switching.rd_budget": 0.5})
    group = TrackerBuilder(model_dir).multi(params, RuntimeConfig(intra_op_threads=1), 2)
    try:
        clip = (side_by_side(read_frame(a), read_frame(b)) for a, b in zip(yamaha.frames, girl.frames, strict=False))
        group.init(next(clip), [b for b in starts if b is not None])
        on_one, holds = [], set()
        for k in range(1, frames):
            motorbike, girl_record = group.step(next(clip)).records
            holds.add(motorbike.hold)
            if overlap(motorbike.box, girl_record.box) >= OVERLAP:
                on_one.append(k)
        assert not on_one, f"two tracks on one object at frames {on_one[:5]}..."
        assert "rival" in holds  # the log says why the motorbike's box stayed
    finally:
        group.close()
