"""The detection stage: the detector the switch chose runs, and the FD's doubts are answered.

The switch (:mod:`hclt_cli.loop.switching`) decides which detector a frame should get;
this stage runs it and settles what the frame goes on with. An FD detection that doubts
itself (confidence below ``fd_fallback_score``) or, in the economy schedule, strays from
the prediction (the drift guard) is replaced by an RD detection on the same frame, where
the budget grants one. Where it does not, a stray box is caught by the drift guard, as in
the paper, and a doubtful one does not move the track: the last box is reported again
(``held``) with the FD's low confidence, so the quality falls as it should, and the
observer coasts. Followed, a doubtful FD box on a frame the RD did not check was where
budgeted runs lost their targets: the FD settles on the background, confident again a
frame later, and the next RD search starts from there. On an economy RD frame the FD
searches too, and whether its box agreed with the RD's sets how long the next FD run may
be (only after an FD run: there is nothing to judge after an RD frame).

The detectors are passed to each call, not kept: the ones to run are the loop's own,
which a profiler may have wrapped since the loop was built.
"""

from __future__ import annotations

import math

import numpy as np

from hclt_cli.detectors.base import Detection, FastDetector, ReliableDetector
from hclt_cli.geometry import Box
from hclt_cli.loop.assembly import Detected, Prediction
from hclt_cli.loop.budget import Cause, RDBudget
from hclt_cli.loop.fd_training import FDTraining
from hclt_cli.loop.switching import Choice, Decision, Switch
from hclt_cli.params import HCLTParams


class DetectionStage:
    """One frame's detection; keeps the frame on which the RD last gave the track its box."""

    def __init__(self, switch: Switch, budget: RDBudget, fd_training: FDTraining) -> None:
        self.switch, self.budget, self.fd_training = switch, budget, fd_training
        self._rd_frame = 0

    def reset(self, index: int) -> None:
        """The track (re)starts in frame ``index``, whose box the RD's size smoothing starts from."""
        self._rd_frame = index

    def detect(self, rd: ReliableDetector, fd: FastDetector, frame: np.ndarray, index: int, decision: Decision,
               prediction: Prediction, last: Box, lost: bool, params: HCLTParams) -> Detected:
        """The detection of frame ``index`` around ``prediction``, by the detector
        ``decision`` chose or the RD in its place; ``last`` is the box reported last."""
        sw = params.switching
        center, size = prediction.center, prediction.size
        if decision.choice is Choice.FD:
            det = self.fd_training.detect(fd, frame, center, size)
            stray = self.switch.economy and strays(det.box, prediction.anchor, params)
            if det.confidence >= sw.fd_fallback_score and not stray:
                return Detected(Choice.FD, det, decision.reason)
            replaced = self.budget.grant(Cause.LOST if lost else Cause.DRIFT if stray else Cause.DOUBT)
            self.switch.fallback(replaced)
            if not replaced:
                if stray:
                    return Detected(Choice.FD, det, decision.reason)
                return Detected(Choice.FD, Detection(last, det.score, det.confidence), decision.reason, held=True)
            det = rd.detect(frame, center, size, elapsed=self._rd_elapsed(index))
            self.switch.vouch(det.confidence)
            return Detected(Choice.RD, det, "drift" if stray else "fallback")
        elapsed = self._rd_elapsed(index)
        det = rd.detect(frame, center, size, elapsed=elapsed)
        self.switch.vouch(det.confidence)
        if not self.switch.economy or elapsed == 1 or lost or self.switch.gated:
            return Detected(Choice.RD, det, decision.reason)
        check = self.fd_training.detect(fd, frame, center, size)
        iou = check.box.iou(det.box)
        self.switch.agreement(iou >= sw.agree_iou)
        return Detected(Choice.RD, det, decision.reason, fd_check_iou=iou)

    def _rd_elapsed(self, index: int) -> int:
        """Frames since the RD last gave the track its size (its size smoothing catches up
        on them); from now on, frame ``index``."""
        elapsed = max(index - self._rd_frame, 1)
        self._rd_frame = index
        return elapsed


def strays(box: Box, anchor: tuple[float, float], params: HCLTParams) -> bool:
    """The drift guard's test: ``box`` is more than ``γ`` diagonals from ``anchor``, the
    observer's prediction (never, without feedback)."""
    return params.observer.use_feedback and math.dist(box.center, anchor) > params.drift_guard.gamma * box.diag
