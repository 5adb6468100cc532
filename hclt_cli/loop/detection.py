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
frame later, and the next RD search starts from there. Where the RD has a narrower,
cheaper search (:attr:`~hclt_cli.detectors.base.ReliableDetector.narrow_region`) and
``narrow_checks`` asks for it, a doubt or a stray box of a NORMAL frame is checked with it,
centred where the FD searched: the place is about known, and the check costs less than a
full search (and, on a camera that does not wait, fits between two frames where a full
one does not). By default (``auto``) they run only where a usual RD step takes longer
than the frame interval at ``f_target`` and a narrower one does not: where the RD keeps
up, or where even the narrower call misses frames, the target may move farther between
two frames taken than the narrower region reaches. On an economy RD frame the
FD searches too, and whether its box agreed with the RD's sets how long the next FD run
may be (only after an FD run: there is nothing to judge after an RD frame).

Where the loop tracks one of several targets, its :class:`Peers` say whether a target
stepping before it runs the RD on the frame; where one does and the budget schedule's
next re-anchoring is half due or more, the re-anchoring is taken on this frame instead
(reason ``beside``), after the FD detection: where the targets step at once, the two
calls share the frame's time, so the schedule's calls cost little where the frame pays
for an RD call already.

The detectors are passed to each call, not kept: the ones to run are the loop's own,
which a profiler may have wrapped since the loop was built.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from hclt_cli.detectors.base import Detection, FastDetector, ReliableDetector
from hclt_cli.geometry import Box
from hclt_cli.loop.assembly import Detected, Prediction
from hclt_cli.loop.budget import Cause, RDBudget
from hclt_cli.loop.fd_training import FDTraining
from hclt_cli.loop.switching import Choice, Decision, Switch
from hclt_cli.params import HCLTParams


class Peers(Protocol):
    """The other targets of a frame, for a loop that tracks one of several (see
    :mod:`hclt_cli.loop.multi`)."""

    def announce(self, runs_rd: bool) -> None:
        """This target's detection runs the RD on the frame (or not): said once a frame,
        before the RD runs."""

    def ahead_run_rd(self) -> bool:
        """Whether a target that steps before this one on the frame runs the RD in its
        detection (waiting, where they step at once, until each has said so)."""


class DetectionStage:
    """One frame's detection; keeps the frame on which the RD last gave the track its box."""

    def __init__(self, switch: Switch, budget: RDBudget, fd_training: FDTraining) -> None:
        self.switch, self.budget, self.fd_training = switch, budget, fd_training
        self._rd_frame = 0
        self.peers: Peers | None = None
        """The other targets of a multi-target loop (None: this loop tracks one)."""

    def reset(self, index: int) -> None:
        """The track (re)starts in frame ``index``, whose box the RD's size smoothing starts from."""
        self._rd_frame = index

    def detect(self, rd: ReliableDetector, fd: FastDetector, frame: np.ndarray, index: int, decision: Decision,
               prediction: Prediction, last: Box, lost: bool, params: HCLTParams) -> Detected:
        """The detection of frame ``index`` around ``prediction``, by the detector
        ``decision`` chose or the RD in its place; ``last`` is the box reported last.
        The :attr:`peers` hear whether the RD runs as soon as that is decided, before it runs."""
        sw = params.switching
        center, size = prediction.center, prediction.size
        if decision.choice is Choice.FD:
            det = self.fd_training.detect(fd, frame, prediction.fd_center, size)
            stray = self.switch.economy and strays(det.box, prediction.anchor, params)
            if det.confidence >= sw.fd_fallback_score and not stray:
                if not self._early(lost):
                    self._announce(False)
                    return Detected(Choice.FD, det, decision.reason)
                self._announce(True)
                return Detected(Choice.RD, self._rd_in_place(rd, frame, index, prediction), "beside")
            replaced = self.budget.grant(Cause.LOST if lost else Cause.DRIFT if stray else Cause.DOUBT)
            self.switch.fallback(replaced)
            self._announce(replaced)
            if not replaced:
                if stray:
                    return Detected(Choice.FD, det, decision.reason)
                return Detected(Choice.FD, Detection(last, det.score, det.confidence), decision.reason, held=True)
            narrow = None if lost else self._narrow(rd, sw.narrow_checks)
            det = self._rd_in_place(rd, frame, index, prediction, narrow)
            return Detected(Choice.RD, det, "drift" if stray else "fallback", narrow=narrow is not None)
        self._announce(True)
        elapsed = self._rd_elapsed(index)
        det = rd.detect(frame, center, size, elapsed=elapsed)
        self.switch.vouch(det.confidence)
        if not self.switch.economy or elapsed == 1 or lost or self.switch.gated:
            return Detected(Choice.RD, det, decision.reason)
        check = self.fd_training.detect(fd, frame, center, size)
        iou = check.box.iou(det.box)
        self.switch.agreement(iou >= sw.agree_iou)
        return Detected(Choice.RD, det, decision.reason, fd_check_iou=iou)

    def _rd_in_place(self, rd: ReliableDetector, frame: np.ndarray, index: int, prediction: Prediction,
                     narrow: float | None = None) -> Detection:
        """The RD's detection of frame ``index`` in the FD's place, and the switch told how
        sure it is (the FD takes over next only from a sure one). A ``narrow`` search (the
        RD's narrower region) is centred where the FD searched: a region three target
        sizes wide around the last box lost fast targets that the FD, searching at the
        prediction, had nearly found."""
        center, scale = (prediction.center, 1.0) if narrow is None else (prediction.fd_center, narrow)
        det = rd.detect(frame, center, prediction.size, search_scale=scale, elapsed=self._rd_elapsed(index))
        self.switch.vouch(det.confidence)
        return det

    def _narrow(self, rd: ReliableDetector, checks: str) -> float | None:
        """The search scale of the RD's check of an FD's doubt: its narrower region where
        it has one and ``checks`` asks for it (``auto``: where a usual RD step misses the
        next frame at ``f_target`` and a narrower one does not), else None (the usual
        search)."""
        region = rd.narrow_region
        if region is None or checks == "off":
            return None
        return region if checks == "on" or self.switch.narrow_pays(region) else None

    def _early(self, lost: bool) -> bool:
        """Whether the schedule's next re-anchoring is taken on this frame, after an FD
        detection that did not doubt itself: only beside peers, where one stepping
        before this target runs the RD on the frame (then this call shares its time),
        and where the schedule is due enough and the budget grants it."""
        return (self.peers is not None and not lost and self.switch.early_due and self.peers.ahead_run_rd()
                and self.switch.take_early())

    def _announce(self, runs_rd: bool) -> None:
        if self.peers is not None:
            self.peers.announce(runs_rd)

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
