"""Re-detection after absence: does a tracker say the target is gone while it is, and
how soon does it find the target again when it comes back?

The VOT-LT F-score (:mod:`hclt_cli.eval.longterm`) folds both halves of long-term
tracking into one number; these two scores tell which half a tracker is missing, which
is what a recovery mechanism such as HCLT's distracted search is built for.

* **Absent frames flagged**: of the frames where the target is absent, the share on
  which the tracker gave no box or a confidence below ``τ``, the threshold at which its
  F-score is reached (so each tracker is read at the operating point its own F-score
  chose; for HCLT every LOST frame has confidence 0 and is flagged at any ``τ > 0``).
* **Returns**: each maximal run of absent frames after which the target is visible
  again is one return, at the first visible frame. The target is *re-found* on the first
  frame from there whose box overlaps the ground truth by IoU ≥ 0.5, searched up to the
  next absence (or the end of the sequence); *frames to re-find* counts from the return,
  0 when the tracker is on the target on the very frame it comes back. A return that is
  never re-found counts against the re-found share and has no latency.

Frames are those of :func:`hclt_cli.eval.longterm.sequence_outcomes` (init frame left
out); the frame numbers reported are the sequence's own (init frame = 0).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from hclt_cli.eval.longterm import FAILURE_IOU, FrameOutcomes

CONVENTIONS = {
    "absent_flagged": "share of target-absent frames with no box or confidence < tau (the tracker's F-optimal tau)",
    "returns": "a run of absent frames followed by a visible one; re-found = first frame from the return with "
               "IoU >= 0.5, searched up to the next absence; frames counted from the return (0 = at once)",
}


@dataclass(frozen=True, slots=True)
class Return:
    """The target comes back after an absence."""

    sequence: str
    frame: int
    """First visible frame after the absence (sequence frame number)."""
    absent_frames: int
    """Length of the absence that ends here."""
    refound_after: int | None
    """Frames from the return to the first frame with IoU ≥ 0.5; None if never."""


@dataclass(frozen=True)
class RedetectionReport:
    """One tracker's absence awareness and re-detection over a set of sequences."""

    tau: float
    absent_frames: int
    absent_flagged: int
    returns: tuple[Return, ...]

    @property
    def flagged_share(self) -> float:
        return self.absent_flagged / self.absent_frames if self.absent_frames else math.nan

    @property
    def refound_share(self) -> float:
        if not self.returns:
            return math.nan
        return sum(r.refound_after is not None for r in self.returns) / len(self.returns)

    @property
    def median_frames_to_refind(self) -> float:
        found = [r.refound_after for r in self.returns if r.refound_after is not None]
        return float(np.median(found)) if found else math.nan

    def as_dict(self) -> dict[str, Any]:
        return {
            "tau": self.tau, "absent_frames": self.absent_frames, "absent_flagged": self.absent_flagged,
            "flagged_share": self.flagged_share, "refound_share": self.refound_share,
            "median_frames_to_refind": self.median_frames_to_refind,
            "returns": [{"sequence": r.sequence, "frame": r.frame, "absent_frames": r.absent_frames,
                         "refound_after": r.refound_after} for r in self.returns],
        }


def find_returns(present: np.ndarray) -> list[tuple[int, int, int]]:
    """``(return index, absence length, search end)`` for each run of absent frames that
    a visible frame follows; indices into ``present``, the search end exclusive (the
    start of the next absence, or the length)."""
    present = np.asarray(present, dtype=bool)
    n = len(present)
    found = []
    i = 0
    while i < n:
        if present[i]:
            i += 1
            continue
        start = i
        while i < n and not present[i]:
            i += 1
        if i < n:
            end = i
            while end < n and present[end]:
                end += 1
            found.append((i, i - start, end))
    return found


def redetection_report(outcomes: Mapping[str, FrameOutcomes], tau: float,
                       iou_threshold: float = FAILURE_IOU) -> RedetectionReport:
    """The report over ``outcomes`` (per sequence, init frame left out) at threshold
    ``tau`` (NaN confidences never pass it, as in the F-score)."""
    absent = flagged = 0
    returns = []
    for name, o in outcomes.items():
        with np.errstate(invalid="ignore"):
            passes = o.has_box & (o.confidences >= tau)  # NaN is False
        gone = ~o.present
        absent += int(gone.sum())
        flagged += int((gone & ~passes).sum())
        for index, length, end in find_returns(o.present):
            hits = np.nonzero(o.overlaps[index:end] >= iou_threshold)[0]
            after = int(hits[0]) if len(hits) else None
            returns.append(Return(name, index + 1, length, after))
    return RedetectionReport(tau, absent, flagged, tuple(returns))
