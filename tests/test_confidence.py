"""Calibrated confidences: one scale for every detector."""

import math

import pytest

from hclt_cli.detectors.confidence import LOGIT_LIMIT, ScoreScale, logit


def test_logit_is_the_inverse_of_the_sigmoid_and_clipped():
    for p in (0.01, 0.3, 0.5, 0.9, 0.999):
        assert 1.0 / (1.0 + math.exp(-logit(p))) == pytest.approx(p)
    assert logit(0.0) == -LOGIT_LIMIT and logit(1.0) == LOGIT_LIMIT and logit(1.0 - 1e-20) == LOGIT_LIMIT


def test_score_scale_is_a_logistic_around_its_center():
    scale = ScoreScale(center=4.0, width=2.0)
    assert scale(4.0) == pytest.approx(0.5)
    assert scale(6.0) == pytest.approx(1.0 / (1.0 + math.exp(-1.0)))
    assert scale(-1000.0) == pytest.approx(0.0) and scale(1000.0) == pytest.approx(1.0)  # no overflow
    assert scale(3.0) < scale(4.0) < scale(5.0)


def test_a_flat_scale_is_refused():
    with pytest.raises(ValueError):
        ScoreScale(center=0.0, width=0.0)


def test_saturated_and_honest_scores_land_on_one_scale():
    """NanoTrack's foreground logit of 2.8 (softmax 0.94, background) and ViTTrack's raw
    0.3 are both background: each model's own scale says so, where the raw scores would
    call the first one a confident detection."""
    from hclt_cli.detectors.nanotrack import SCORE_SCALES
    from hclt_cli.detectors.vittrack import SCORE_SCALE as VITTRACK

    nanotrack = SCORE_SCALES["nanotrack-v3"]
    assert nanotrack(2.75) < 0.3 and VITTRACK(logit(0.3)) < 0.3
    assert nanotrack(12.0) > 0.9 and VITTRACK(logit(0.7)) > 0.9
