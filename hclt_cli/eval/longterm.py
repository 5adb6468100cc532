"""Long-term scores: VOT-LT tracking precision, recall and F, and the confidence as a
failure detector (the paper's Fig. 11 and Fig. 16).

One-pass AUC (:mod:`hclt_cli.eval.metrics`) cannot tell a tracker that says "lost" while
the target is gone from one that keeps a confident box on the background. These scores
can, because they read the tracker's per-frame confidence (``score`` in the result files;
for HCLT ``Q_t``, and 0 while LOST) next to its boxes and the absent-target frames.

**Tracking precision / recall / F** (Lukežič et al., "Now you see me", 2018; VOT-LT).
At a confidence threshold ``τ`` a frame *has a prediction* when the tracker gave a box
and its confidence is ``>= τ``. Then

* ``Pr(τ)`` = mean IoU over the frames with a prediction. A prediction on a frame where
  the target is absent scores IoU 0, so confident boxes on absent frames cost precision.
  If no frame has a prediction, ``Pr = 1`` and ``Re = 0`` (the toolkit's convention);
* ``Re(τ)`` = the summed IoU of those frames / the number of frames where the target is
  present;
* ``F(τ) = 2·Pr·Re / (Pr + Re)``, 0 where ``Pr + Re = 0``; the F-score is its maximum,
  reported with the ``Pr``, ``Re`` and ``τ`` where it is reached (the highest ``τ`` on ties).

Thresholds are :func:`thresholds` of the confidences (votchallenge/toolkit
``vot/analysis/longterm.py: determine_thresholds``), taken once per tracker from the
frames of all sequences where it gave a box, so that every sequence is scored at the same
thresholds. The overall curves are the mean of the per-sequence ``Pr`` and ``Re`` curves,
then ``F`` and its maximum: the toolkit's ``PrecisionRecallCurve`` + ``FScoreCurve``, and
pysot's ``f1_benchmark.py``.
Where hclt departs from the toolkit, on purpose:

* a frame without a box is no prediction at any ``τ`` (the paper's ``A_t(τ) = ∅``); the
  toolkit counts an empty region whose confidence passes ``τ`` as a prediction of
  overlap 0. A NaN confidence never passes (as in the toolkit; pysot reads it as 0).
  A confidence of 0 passes at ``-inf`` (as in the toolkit; pysot's ``calculate_f1``
  admits only confidences ``> 0`` there, which would drop every LOST frame of HCLT);
* duplicate thresholds are dropped (they only repeat a point of the curve);
* IoU is :func:`hclt_cli.geometry.iou` on continuous boxes, the same as the AUC's, not
  the toolkit's rasterised overlap clipped to the image;
* :func:`longterm_report` leaves out the init frame (frame 0): its box is the given GT
  box, not the tracker's. Kept with the confidence 1 the runner stores, it would put a
  perfect frame at the top of every curve; the toolkit stores it as a special region
  (overlap 0, confidence 0) that still counts as visible.

**Failure detector** (paper §4, Fig. 16). Each tracked frame is a *failure* (the positive
class) when the target is present and the IoU is below 0.5 (no box included), or when the
target is absent and the tracker still gave a box: that box is on something else. A
frame without a box while the target is absent is a success. The detector's score is
``1 − confidence``, so a low ``Q_t`` predicts failure: the ROC (FPR, TPR) and the PR
(recall, precision) curves sweep a threshold over every distinct score, the ROC AUC is
the trapezoid area, and the PR summary is the average precision
``Σ (R_k − R_{k−1}) P_k`` (no interpolation). The confusion matrix at the paper's
``τ = 0.3`` predicts failure where ``confidence < τ``. A NaN confidence counts as the
lowest, a predicted failure. Frames of all sequences are pooled, as the paper pools its
sampled frames.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hclt_cli.eval.datasets import Sequence as EvalSequence
from hclt_cli.eval.metrics import is_box
from hclt_cli.eval.results import SequenceResult
from hclt_cli.geometry import Box, iou

RESOLUTION = 100
"""Number of thresholds including ±inf, as the toolkit's ``_Thresholds.resolution``."""
FAILURE_IOU = 0.5
"""IoU below which a frame with the target present is a tracking failure (paper Fig. 16)."""
QUALITY_THRESHOLD = 0.3
"""The paper's ``τ`` for the failure detector's confusion matrix: failure if ``Q_t < τ``."""


@dataclass(frozen=True, eq=False)
class FrameOutcomes:
    """What the long-term scores need from one sequence, one entry per frame."""

    overlaps: np.ndarray
    """IoU with the GT; 0 where the target is absent or the tracker gave no box."""
    present: np.ndarray
    """The GT has a box (the target is visible)."""
    has_box: np.ndarray
    """The tracker gave a box (finite, positive size)."""
    confidences: np.ndarray


@dataclass(frozen=True, eq=False)
class PrCurve:
    """Tracking precision and recall over thresholds, and the point of maximum F."""

    thresholds: np.ndarray
    """Descending: ``+inf`` first (no frame passes), ``-inf`` last (every box passes)."""
    precision: np.ndarray
    recall: np.ndarray
    f: np.ndarray
    f_score: float
    pr: float
    """Precision where F is maximal."""
    re: float
    """Recall where F is maximal."""
    tau: float
    """The threshold where F is maximal."""


@dataclass(frozen=True)
class ConfusionMatrix:
    """Failure (positive) against success, predicted by ``confidence < tau``."""

    tau: float
    tp: int
    fp: int
    fn: int
    tn: int

    @property
    def precision(self) -> float:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else math.nan

    @property
    def recall(self) -> float:
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else math.nan

    @property
    def fpr(self) -> float:
        return self.fp / (self.fp + self.tn) if self.fp + self.tn else math.nan


@dataclass(frozen=True, eq=False)
class FailureDetection:
    """The confidence as a detector of tracking failure: ROC and PR with their areas.

    ``thresholds`` are the failure scores ``1 − confidence``, descending; point ``k`` of
    both curves predicts failure where the score is ``>= thresholds[k]``. The ROC starts
    at (0, 0) and the PR curve at (recall 0, precision 1), one point more than there are
    thresholds. Areas are NaN when the frames hold no failure or no success.
    """

    thresholds: np.ndarray
    fpr: np.ndarray
    tpr: np.ndarray
    roc_auc: float
    recall: np.ndarray
    precision: np.ndarray
    average_precision: float
    n_positive: int
    n_negative: int
    confusion: ConfusionMatrix


@dataclass(frozen=True, eq=False)
class LongTermReport:
    """One tracker's long-term scores over a set of sequences."""

    overall: PrCurve
    """Mean of the per-sequence Pr and Re curves, then F (the VOT-LT overall)."""
    sequences: dict[str, PrCurve]
    """Per sequence, at the same thresholds as ``overall``."""
    failure: FailureDetection
    """Frames of all sequences pooled."""

    def row(self) -> dict[str, float]:
        """The table row: F, Pr, Re, τ, failure-detector ROC AUC and average precision."""
        o = self.overall
        return {"f_score": o.f_score, "precision": o.pr, "recall": o.re, "tau": o.tau,
                "roc_auc": self.failure.roc_auc, "average_precision": self.failure.average_precision}

    def as_dict(self) -> dict[str, Any]:
        """Everything, JSON-ready (curves as lists, ±inf thresholds as ±Infinity)."""
        c = self.failure.confusion
        return {
            **self.row(),
            "curve": _curve_dict(self.overall),
            "sequences": {name: {"f_score": s.f_score, "precision": s.pr, "recall": s.re, "tau": s.tau}
                          for name, s in self.sequences.items()},
            "failure": {
                "n_positive": self.failure.n_positive,
                "n_negative": self.failure.n_negative,
                "confusion": {"tau": c.tau, "tp": c.tp, "fp": c.fp, "fn": c.fn, "tn": c.tn},
                "roc": {"fpr": self.failure.fpr.tolist(), "tpr": self.failure.tpr.tolist()},
                "pr": {"recall": self.failure.recall.tolist(), "precision": self.failure.precision.tolist()},
            },
        }


CONVENTIONS = {
    "longterm": "VOT-LT: a prediction = a box with confidence >= tau; Pr = mean IoU over predictions "
                "(absent target: IoU 0), Re = summed IoU / frames with the target present; no prediction: "
                "Pr 1, Re 0; overall = mean of per-sequence Pr and Re at shared thresholds, F = max over tau",
    "longterm_thresholds": "up to 98 sampled confidences of the tracker over all sequences, plus +-inf",
    "longterm_frames": "init frame excluded; a frame without a box is never a prediction",
    "failure_detector": "failure = IoU < 0.5 with the target present, or a box with the target absent; "
                        "score 1 - confidence; ROC AUC trapezoid, average precision sum (R_k - R_k-1) P_k; "
                        "confusion at confidence < 0.3",
}
"""What the JSON report says about these scores, next to the one-pass conventions."""


def frame_outcomes(boxes: Sequence[Box | None], confidences: Sequence[float] | np.ndarray,
                   gt: Sequence[Box | None]) -> FrameOutcomes:
    """The per-frame facts of one sequence; a GT of None is an absent target, a
    prediction that is None, not finite or of non-positive size is "no box"."""
    if not len(boxes) == len(confidences) == len(gt):
        raise ValueError(f"{len(boxes)} boxes, {len(confidences)} confidences, {len(gt)} GT frames")
    present = np.array([truth is not None and truth.is_finite() for truth in gt], dtype=bool)
    has_box = np.array([is_box(b) for b in boxes], dtype=bool)
    overlaps = np.zeros(len(gt))
    for i, (pred, truth) in enumerate(zip(boxes, gt, strict=True)):
        if truth is not None and present[i] and is_box(pred):
            overlaps[i] = iou(pred, truth)
    return FrameOutcomes(_frozen(overlaps), _frozen(present), _frozen(has_box),
                         _frozen(np.asarray(confidences, dtype=float)))


def thresholds(confidences: np.ndarray, resolution: int = RESOLUTION) -> np.ndarray:
    """Confidence thresholds, descending, ``+inf`` first and ``-inf`` last.

    As the toolkit's ``determine_thresholds``: NaN dropped, the rest sorted descending;
    with more than ``resolution − 2`` of them, ``resolution − 2`` are taken at indices
    ``round(linspace(δ, n − δ, resolution − 2))``, ``δ = floor(n / (resolution − 2))``;
    otherwise all. Duplicates are then dropped.
    """
    if resolution < 3:
        raise ValueError(f"resolution {resolution}: need at least 3 (the two infinities and one value)")
    values = np.asarray(confidences, dtype=float)
    scores = np.sort(values[~np.isnan(values)])[::-1]
    n, inner = len(scores), resolution - 2
    if n > inner:
        delta = n // inner
        scores = scores[np.round(np.linspace(delta, n - delta, inner)).astype(int)]
    inner_values = np.unique(scores)[::-1]
    return _frozen(np.concatenate([[math.inf], inner_values, [-math.inf]]))


def sequence_curve(outcomes: FrameOutcomes, taus: np.ndarray) -> PrCurve:
    """Pr, Re and F of one sequence at each threshold of ``taus`` (descending)."""
    n_present = int(outcomes.present.sum())
    if n_present == 0:
        raise ValueError("no frame with the target present: recall is undefined")
    conf = np.where(outcomes.has_box, outcomes.confidences, np.nan)
    passes = conf[None, :] >= np.asarray(taus)[:, None]  # NaN never passes
    counts = passes.sum(axis=1)
    sums = (passes * outcomes.overlaps[None, :]).sum(axis=1)
    precision = np.divide(sums, counts, out=np.ones(len(taus)), where=counts > 0)
    recall = sums / n_present  # 0 where nothing passes
    return _curve(np.asarray(taus, dtype=float), precision, recall)


def average_curves(curves: Sequence[PrCurve]) -> PrCurve:
    """The overall curve: mean Pr and mean Re at each threshold, then F and its max."""
    if not curves:
        raise ValueError("no curves to average")
    taus = curves[0].thresholds
    if any(not np.array_equal(c.thresholds, taus) for c in curves):
        raise ValueError("curves were computed at different thresholds")
    precision = np.mean([c.precision for c in curves], axis=0)
    recall = np.mean([c.recall for c in curves], axis=0)
    return _curve(taus, precision, recall)


def failure_labels(outcomes: FrameOutcomes, iou_threshold: float = FAILURE_IOU) -> np.ndarray:
    """True where a frame is a tracking failure (the detector's positive class)."""
    missed = outcomes.present & (outcomes.overlaps < iou_threshold)
    false_box = ~outcomes.present & outcomes.has_box
    return _frozen(missed | false_box)


def confusion_matrix(failures: np.ndarray, confidences: np.ndarray,
                     tau: float = QUALITY_THRESHOLD) -> ConfusionMatrix:
    """Counts of the detector "failure if confidence < tau" (NaN: predicted failure)."""
    failures = np.asarray(failures, dtype=bool)
    conf = np.asarray(confidences, dtype=float)
    predicted = np.isnan(conf) | (conf < tau)
    return ConfusionMatrix(
        tau=float(tau),
        tp=int((predicted & failures).sum()),
        fp=int((predicted & ~failures).sum()),
        fn=int((~predicted & failures).sum()),
        tn=int((~predicted & ~failures).sum()),
    )


def failure_detection(failures: np.ndarray, confidences: np.ndarray,
                      tau: float = QUALITY_THRESHOLD) -> FailureDetection:
    """ROC and PR of the score ``1 − confidence`` as a predictor of ``failures``."""
    failures = np.asarray(failures, dtype=bool)
    conf = np.asarray(confidences, dtype=float)
    if failures.shape != conf.shape:
        raise ValueError(f"{failures.shape} labels for {conf.shape} confidences")
    score = 1.0 - np.where(np.isnan(conf), -math.inf, conf)
    order = np.argsort(-score, kind="stable")
    score, labels = score[order], failures[order]
    # the last frame of each run of equal scores closes one operating point
    last = np.r_[score[1:] != score[:-1], True] if len(score) else np.zeros(0, dtype=bool)
    tp = np.cumsum(labels)[last]
    fp = np.cumsum(~labels)[last]
    n_pos, n_neg = int(failures.sum()), int((~failures).sum())
    tpr = np.r_[0.0, tp / n_pos] if n_pos else np.full(len(tp) + 1, math.nan)
    fpr = np.r_[0.0, fp / n_neg] if n_neg else np.full(len(fp) + 1, math.nan)
    precision = np.r_[1.0, tp / np.maximum(tp + fp, 1)]
    recall = tpr
    roc_auc = float(np.sum(np.diff(fpr) * (tpr[1:] + tpr[:-1]) / 2)) if n_pos and n_neg else math.nan
    ap = float(np.sum(np.diff(recall) * precision[1:])) if n_pos and n_neg else math.nan
    return FailureDetection(
        thresholds=_frozen(score[last]), fpr=_frozen(fpr), tpr=_frozen(tpr), roc_auc=roc_auc,
        recall=_frozen(recall), precision=_frozen(precision), average_precision=ap,
        n_positive=n_pos, n_negative=n_neg, confusion=confusion_matrix(failures, conf, tau),
    )


def sequence_outcomes(results: Mapping[str, SequenceResult],
                      sequences: Sequence[EvalSequence]) -> dict[str, FrameOutcomes]:
    """Per sequence, the frame outcomes of one tracker's stored results
    (``results[seq.name]``), the init frame left out (module docstring)."""
    if not sequences:
        raise ValueError("no sequences to score")
    outcomes = {}
    for seq in sequences:
        result = results.get(seq.name)
        if result is None:
            raise ValueError(f"no result for sequence {seq.name}")
        if len(result.boxes) != len(seq.gt):
            raise ValueError(f"{seq.name}: {len(result.boxes)} result rows for {len(seq.gt)} frames")
        outcomes[seq.name] = frame_outcomes(result.boxes[1:], result.scores[1:], seq.gt[1:])
    return outcomes


def scoreable(sequences: Sequence[EvalSequence]) -> list[EvalSequence]:
    """The sequences the long-term measures can score: those whose target shows in a frame
    after the first (recall is a share of those frames, the init frame left out)."""
    return [s for s in sequences if any(box is not None for box in s.gt[1:])]


def longterm_report(results: Mapping[str, SequenceResult], sequences: Sequence[EvalSequence], *,
                    resolution: int = RESOLUTION, failure_iou: float = FAILURE_IOU,
                    tau: float = QUALITY_THRESHOLD) -> LongTermReport:
    """One tracker's long-term scores from its stored results (``results[seq.name]``,
    as in :class:`hclt_cli.eval.report.TrackerReport`), init frames left out."""
    return outcomes_report(sequence_outcomes(results, sequences), resolution=resolution,
                           failure_iou=failure_iou, tau=tau)


def outcomes_report(outcomes: Mapping[str, FrameOutcomes], *, resolution: int = RESOLUTION,
                    failure_iou: float = FAILURE_IOU, tau: float = QUALITY_THRESHOLD) -> LongTermReport:
    """:func:`longterm_report` from per-sequence outcomes already at hand."""
    boxed = [o.confidences[o.has_box] for o in outcomes.values()]
    taus = thresholds(np.concatenate(boxed), resolution)
    per_seq = {}
    for name, o in outcomes.items():
        try:
            per_seq[name] = sequence_curve(o, taus)
        except ValueError as err:
            raise ValueError(f"{name}: {err} after the init frame") from None
    labels = np.concatenate([failure_labels(o, failure_iou) for o in outcomes.values()])
    confs = np.concatenate([o.confidences for o in outcomes.values()])
    return LongTermReport(average_curves(list(per_seq.values())), per_seq,
                          failure_detection(labels, confs, tau))


def _curve(taus: np.ndarray, precision: np.ndarray, recall: np.ndarray) -> PrCurve:
    total = precision + recall
    f = np.divide(2 * precision * recall, total, out=np.zeros(len(taus)), where=total > 0)
    best = int(np.argmax(f))  # first maximum = highest threshold
    return PrCurve(_frozen(taus), _frozen(precision), _frozen(recall), _frozen(f),
                   float(f[best]), float(precision[best]), float(recall[best]), float(taus[best]))


def _curve_dict(curve: PrCurve) -> dict[str, list[float]]:
    return {"thresholds": curve.thresholds.tolist(), "precision": curve.precision.tolist(),
            "recall": curve.recall.tolist(), "f": curve.f.tolist()}


def _frozen(values: np.ndarray) -> np.ndarray:
    """Results are records: read-only arrays, so a plot cannot edit them."""
    values = np.array(values)
    values.setflags(write=False)
    return values
