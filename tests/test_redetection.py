"""Absence awareness and re-detection, against hand-made sequences."""

from __future__ import annotations

import math

import numpy as np

from hclt_cli.eval.longterm import frame_outcomes
from hclt_cli.eval.redetection import find_returns, redetection_report
from hclt_cli.geometry import Box

GT = Box(0, 0, 10, 10)
OFF = Box(100, 100, 10, 10)  # on something else: IoU 0


def test_find_returns():
    #          0  1  2  3  4  5  6  7  8
    present = [1, 0, 0, 1, 1, 0, 1, 1, 0]
    # absence 1–2 returns at 3 (search to the next absence at 5); absence 5 returns at 6
    # (search to 8); the absence at 8 never ends, so it is no return.
    assert find_returns(np.array(present, bool)) == [(3, 2, 5), (6, 1, 8)]
    assert find_returns(np.array([0, 0, 1], bool)) == [(2, 2, 3)]
    assert find_returns(np.array([1, 1], bool)) == []


def test_report_by_hand():
    # frame (after init): 0    1     2     3    4    5    6     7
    gt =                 [GT, None, None, GT,  GT,  GT,  None, GT]
    boxes =              [GT, OFF,  None, OFF, OFF, GT,  OFF,  OFF]
    confs =              [0.9, 0.2, 0.0,  0.8, 0.7, 0.9, 0.6,  0.3]
    outcomes = {"A": frame_outcomes(boxes, confs, gt)}
    rep = redetection_report(outcomes, tau=0.5)
    # absent frames 1, 2, 6: frame 1 has confidence 0.2 < τ, frame 2 no box → flagged;
    # frame 6 keeps a confident box on something else → not flagged.
    assert (rep.absent_frames, rep.absent_flagged) == (3, 2)
    assert math.isclose(rep.flagged_share, 2 / 3)
    # return at index 3 (sequence frame 4): on the target from index 5, 2 frames later;
    # return at index 7: never on it again.
    assert [(r.frame, r.absent_frames, r.refound_after) for r in rep.returns] == [(4, 2, 2), (8, 1, None)]
    assert rep.refound_share == 0.5 and rep.median_frames_to_refind == 2.0
    data = rep.as_dict()
    assert data["returns"][1]["refound_after"] is None and data["absent_flagged"] == 2


def test_a_lower_threshold_flags_fewer_frames_and_nan_never_passes():
    gt = [GT, None, None, GT]
    boxes = [GT, OFF, OFF, GT]
    outcomes = {"A": frame_outcomes(boxes, [1.0, 0.3, math.nan, 1.0], gt)}
    assert redetection_report(outcomes, tau=0.5).absent_flagged == 2
    assert redetection_report(outcomes, tau=0.1).absent_flagged == 1  # NaN still flagged
    rep = redetection_report(outcomes, tau=-math.inf)
    assert rep.absent_flagged == 1 and rep.returns[0].refound_after == 0


def test_no_absence_means_no_scores():
    outcomes = {"A": frame_outcomes([GT, GT], [1.0, 1.0], [GT, GT])}
    rep = redetection_report(outcomes, tau=0.5)
    assert rep.returns == () and rep.absent_frames == 0
    assert math.isnan(rep.flagged_share) and math.isnan(rep.refound_share)
    assert math.isnan(rep.median_frames_to_refind)
