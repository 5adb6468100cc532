"""Analysis of stored results: scores per tracker and sequence, speed, and the JSON report.

Reads only result files and ground truth (never runs a tracker), so a report can be
re-made, re-plotted or re-scored under another convention at no cost.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hclt_cli.errors import DatasetError
from hclt_cli.eval.datasets import Sequence
from hclt_cli.eval.metrics import OverallMetrics, OverallScores, SequenceMetrics, overall_metrics, sequence_metrics
from hclt_cli.eval.results import SequenceResult, read_result
from hclt_cli.io.json_out import write_json


@dataclass(frozen=True)
class TrackerReport:
    """One tracker over the evaluated sequences."""

    name: str
    metrics: OverallMetrics
    results: dict[str, SequenceResult]

    @property
    def frames(self) -> int:
        """Frames tracked (init frames excluded), the denominator of the FPS figures and
        the calls per frame: in a real-time evaluation, the frames the tracker took."""
        return sum(r.processed - 1 for r in self.results.values())

    @property
    def missed(self) -> int:
        """Frames answered with a stale box (a real-time evaluation's; 0 otherwise)."""
        return sum(r.missed for r in self.results.values())

    def modelled_ms(self) -> np.ndarray:
        """A real-time evaluation's modelled step costs of the tracked frames the tracker
        took (init frames excluded), in ms; empty otherwise."""
        return np.array([t.cost_ms for r in self.results.values() if r.timeline is not None
                         for t in r.timeline[1:] if not t.stale])

    @property
    def tracking_fps(self) -> float:
        """Frames per second of the tracker call, over all sequences together."""
        total = sum(float(r.tracker_s[1:].sum()) for r in self.results.values())
        return self.frames / total if total > 0 else math.nan

    @property
    def frame_fps(self) -> float:
        """Frames per second of the whole frame (decode + tracker)."""
        total = sum(float(r.frame_s[1:].sum()) for r in self.results.values())
        return self.frames / total if total > 0 else math.nan

    def calls_per_frame(self) -> dict[str, float] | None:
        """A hybrid's detector calls per tracked frame over all sequences (``rd_calls``,
        ``fd_calls``, the RD's by cause ``rd_<cause>``, and ``rd_denied``, the calls the
        budget refused); None for a tracker without records."""
        stored = [r.calls for r in self.results.values()]
        if not stored or any(c is None for c in stored) or not self.frames:
            return None
        keys = stored[0].keys() if stored[0] else ()
        return {k: sum(c[k] for c in stored if c is not None) / self.frames for k in keys}

    def per_frame_ms(self, q: float) -> float:
        """Percentile ``q`` of the per-frame tracker time, in ms."""
        times = np.concatenate([r.tracker_s[1:] for r in self.results.values()])
        return float(np.percentile(times, q) * 1000.0) if len(times) else math.nan


def analyse(tracker: str, sequences: list[Sequence], results_dir: Path, dataset: str,
            otb_plus_one: bool = False) -> TrackerReport:
    """Score one tracker's stored results on ``sequences``."""
    per_seq: list[SequenceMetrics] = []
    results: dict[str, SequenceResult] = {}
    for seq in sequences:
        result = read_result(results_dir, dataset, tracker, seq.name)
        if result is None or len(result.boxes) != len(seq.frames):
            raise DatasetError(f"no complete result for {tracker} on {seq.name} in {results_dir}; "
                               "run the evaluation first")
        results[seq.name] = result
        per_seq.append(sequence_metrics(seq.name, list(result.boxes), list(seq.gt), otb_plus_one=otb_plus_one))
    return TrackerReport(tracker, overall_metrics(per_seq), results)


def _scores(s: OverallScores | SequenceMetrics) -> dict[str, float]:
    return {"auc": s.auc, "precision": s.precision, "norm_precision": s.norm_precision}


def report_dict(reports: list[TrackerReport], *, dataset: str, root: Path, extra: dict[str, Any]) -> dict[str, Any]:
    """The JSON report: conventions, per-tracker overall and per-sequence scores, speed."""
    trackers = {}
    for rep in reports:
        m = rep.metrics
        trackers[rep.name] = {
            "sequence_mean": _scores(m.sequence_mean),
            "frame_pooled": _scores(m.frame_pooled),
            "success_curve": m.sequence_mean.success_curve.tolist(),
            "precision_curve": m.sequence_mean.precision_curve.tolist(),
            "frames": rep.frames,
            "frames_missed": rep.missed,
            "tracking_fps": rep.tracking_fps,
            "frame_fps": rep.frame_fps,
            "tracker_ms_p50": rep.per_frame_ms(50),
            "tracker_ms_p95": rep.per_frame_ms(95),
            "calls_per_frame": rep.calls_per_frame(),
            "sequences": {
                s.name: {**_scores(s), "n_scored": s.n_scored, "tracking_fps": rep.results[s.name].tracking_fps,
                         "frames_missed": rep.results[s.name].missed}
                for s in m.sequences
            },
        }
    return {
        "dataset": dataset,
        "root": str(root),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "conventions": {
            "overall": "sequence_mean = mean of per-sequence curves (OTB); frame_pooled = all frames together",
            "success": "21 IoU thresholds linspace(0,1,21), IoU > t; AUC = mean of the 21 values",
            "precision": "centre error <= 20 px; norm_precision at 0.20",
            "iou": "continuous boxes, centre x + w/2 (docs/conventions.md)",
            "absent_frames": "excluded",
            "first_frame": "the given GT box, scored",
            "fps": ("frames after the init frame / time inside the tracker call (tracking_fps) "
                    "or per whole frame incl. decoding (frame_fps)"),
            "frames": ("frames the tracker took, init frame excluded; frames_missed: frames a real-time "
                       "evaluation answered with the tracker's last box (all frames are scored)"),
        },
        **extra,
        "trackers": trackers,
    }


def write_report(path: Path, report: dict[str, Any]) -> None:
    """Strict JSON, written atomically (:mod:`hclt_cli.io.json_out`): an unbounded
    threshold (the long-term ``±inf``) or an undefined score is ``null``."""
    write_json(path, report)
