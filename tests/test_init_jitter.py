"""benchmarks/init_jitter.py lists the draws where a hybrid lost what its RD kept, and
thins sequences to a lower frame rate."""

import importlib.util
from pathlib import Path

import pytest

from hclt_cli.eval.datasets import Sequence
from hclt_cli.geometry import Box

PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "init_jitter.py"


@pytest.fixture(scope="module")
def init_jitter():
    spec = importlib.util.spec_from_file_location("init_jitter", PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_only_draws_the_hybrid_scored_a_lost_target_below_its_rd_from_the_same_box_are_listed(init_jitter):
    jitters = init_jitter.JITTERS[:init_jitter.DEFAULT_BOXES]
    n = len(jitters)
    summary = {
        "vittrack": {
            "book": {"rd": [0.66, 0.63, 0.30, 0.64, 0.28], "hybrid": [0.30, 0.60, 0.65, 0.64, 0.66]},
            "Girl": {"rd": [0.70] * n, "hybrid": [0.61] * n},  # 0.09 below: a draw, not a loss
        },
        "lightfc": {"yamaha": {"rd": [0.71] * n, "hybrid": [0.71, 0.71, 0.71, 0.71, 0.60]}},
    }
    lost = init_jitter.lost_draws(summary, jitters)
    assert [(r["rd"], r["sequence"], r["first_box"]) for r in lost] == [
        ("vittrack", "book", "ground truth"), ("lightfc", "yamaha", "×0.99")]
    assert lost[0]["rd_auc"] == 0.66 and lost[0]["hybrid_auc"] == 0.30
    # the RD's own bad draws (0.30, 0.28) are not the hybrid's losses, and the means do not hide them
    assert init_jitter.describe((0.5, 0.5, 1.0)) == "+0.5, +0.5 px"


def test_a_thinned_sequence_keeps_every_kth_frame_from_the_first_with_its_ground_truth(init_jitter):
    frames = tuple(Path(f"{i:04d}.jpg") for i in range(1, 8))
    gt = tuple(None if i == 3 else Box(float(i), 0.0, 10.0, 10.0) for i in range(7))
    seq = Sequence("s", "otb", Path("."), frames, gt)
    thinned = init_jitter.every(seq, 3)
    assert thinned.frames == (frames[0], frames[3], frames[6])
    assert thinned.gt == (gt[0], None, gt[6])
    assert thinned.init_box == seq.init_box and thinned.name == "s"
    assert init_jitter.every(seq, 1) == seq
    with pytest.raises(ValueError):
        init_jitter.every(seq, 0)


def test_the_wider_set_of_first_boxes_starts_with_the_default_five_and_has_no_box_twice(init_jitter):
    jitters = init_jitter.JITTERS
    assert jitters[0] == (0.0, 0.0, 1.0) and len(set(jitters)) == len(jitters) == 9
    assert init_jitter.DEFAULT_BOXES == 5
    # a run with --boxes 9 repeats the default run's five draws first, so the two compare box by box
    assert [init_jitter.describe(j) for j in jitters[5:]] == ["+0.5, -0.5 px", "-0.5, -0.5 px", "×1.02", "×0.98"]
