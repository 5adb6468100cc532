"""Real-time scores as reports give them.

:func:`realtime_section` is the ``realtime`` section of a real-time evaluation's report:
the setting, where each sequence's rate and each tracker's costs came from, and per
tracker the frames it took and missed, its modelled step times and its scores over
every frame (the AUC with the rest of the report; here the long-term F, precision and
recall). It reads only stored results and their analysis (:mod:`hclt_cli.eval.report`,
:mod:`hclt_cli.eval.longterm`), so it is re-made from the files at no cost.

:func:`live_score` scores a run on the wall clock by the same rule — the frames the
tracker did not take answered with its last box — so that a measured run on a real
machine (``hclt track --realtime --init-from GT``) can be set beside the modelled one.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from hclt_cli.eval.datasets import Sequence
from hclt_cli.eval.longterm import LongTermReport, frame_outcomes, outcomes_report
from hclt_cli.eval.metrics import sequence_metrics
from hclt_cli.eval.realtime import RealtimeSetting, hold_last, native_rate
from hclt_cli.eval.report import TrackerReport
from hclt_cli.eval.step_costs import StepCosts
from hclt_cli.geometry import Box

CONVENTIONS = {
    "arrival": "frame i arrives at i/fps (the init frame at 0)",
    "answer": ("a tracker free when a frame arrives takes it and is busy for the step's modelled cost; a frame "
               "arriving while it is busy is answered with the box and confidence of the last frame it took "
               "(VOT-RT's zero-order hold); a step ending exactly at an arrival is in time"),
    "grace": "the first `grace` late steps, the init included, are forgiven (VOT's realtime grace)",
    "costs": ("modelled: decode_per_megapixel × the frame's megapixels, plus the tracker's detector calls and "
              "loop step at the profile's (or the calibration's) [costs]; the init frame calls each detector once"),
    "scores": "every frame is scored, stale ones with the box that answered them",
}

LIVE_RULE = ("frames arrive at the source's rate and the tracker takes the newest one whenever it is free (the "
             "live sampler, on the wall clock); a frame it did not take is answered with the box and confidence of "
             "the last frame it took before it; every frame is scored")


def realtime_section(setting: RealtimeSetting, reports: list[TrackerReport], longterm: Mapping[str, LongTermReport],
                     costs: Mapping[str, StepCosts], sequences: list[Sequence], dataset: str, device: str,
                     calibration: Path | None) -> dict[str, Any]:
    """The report's ``realtime`` entry (module docstring)."""
    rates = {}
    for seq in sequences:
        fps, source = (setting.fps, "--realtime") if setting.fps is not None else native_rate(seq.path, dataset)
        rates[seq.name] = {"fps": fps, "source": source}
    trackers = {}
    for rep in reports:
        modelled = rep.modelled_ms()
        lt = longterm[rep.name].row()
        trackers[rep.name] = {
            "frames_processed": rep.frames,
            "frames_missed": rep.missed,
            "missed_share": rep.missed / (rep.frames + rep.missed) if rep.frames + rep.missed else None,
            "modelled_ms_p50": float(np.median(modelled)) if modelled.size else None,
            "modelled_ms_p95": float(np.percentile(modelled, 95)) if modelled.size else None,
            "auc": rep.metrics.sequence_mean.auc,
            "precision": rep.metrics.sequence_mean.precision,
            "lt_f_score": lt["f_score"], "lt_precision": lt["precision"], "lt_recall": lt["recall"],
            "costs": costs[rep.name].describe(),
        }
    return {"setting": setting.describe(), "device": device,
            "calibration": str(calibration) if calibration is not None else None,
            "conventions": CONVENTIONS, "rates": rates, "trackers": trackers}


def live_score(answered: list[tuple[int, Box, float]], gt: tuple[Box | None, ...], frames: int) -> dict[str, Any]:
    """A run's scores over its first ``frames`` frames (at most the ground truth's), from
    the ``(frame index, box, confidence)`` of the frames the tracker answered, the init
    frame among them: every other frame is answered with the last box before it. The
    init frame is scored as the one-pass evaluation scores it (the AUC), and left out of
    the long-term F as the evaluation leaves it out; where no later frame shows the
    target, the long-term F, precision and recall are undefined (None)."""
    frames = min(frames, len(gt))
    held = hold_last(frames, answered)
    truth = list(gt[:frames])
    metrics = sequence_metrics("live", list(held.boxes), truth)
    longterm: dict[str, float | None] = {"f_score": None, "precision": None, "recall": None}
    if any(box is not None for box in truth[1:]):
        longterm = dict(outcomes_report({"live": frame_outcomes(held.boxes[1:], held.scores[1:], truth[1:])}).row())
    return {"rule": LIVE_RULE,
            "frames": frames, "frames_processed": held.processed, "frames_missed": frames - held.processed,
            "auc": metrics.auc, "precision": metrics.precision, "norm_precision": metrics.norm_precision,
            "lt_f_score": longterm["f_score"], "lt_precision": longterm["precision"],
            "lt_recall": longterm["recall"]}
