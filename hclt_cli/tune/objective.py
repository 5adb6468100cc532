"""What a trial is worth: the tracker's scores on the sequences, computed as ``hclt eval``
computes them (sequence-mean success AUC, VOT-LT F-score over the confidences, tracker
FPS), and the objective made of them."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from hclt_cli.errors import ConfigError
from hclt_cli.eval.datasets import Sequence
from hclt_cli.eval.longterm import outcomes_report, scoreable, sequence_outcomes
from hclt_cli.eval.metrics import overall_metrics, sequence_metrics
from hclt_cli.eval.results import SequenceResult
from hclt_cli.eval.runner import EvalSetup, Job, track_job

OBJECTIVES = ("auc", "lt_f", "fps", "mix")


@dataclass(frozen=True)
class TrialScores:
    auc: float
    """Sequence-mean success AUC."""
    lt_f: float
    """VOT-LT F-score over the tracker's confidences; NaN where no sequence can be scored
    long-term (none shows its target after the first frame)."""
    fps: float
    """Tracker FPS: frames after the first over the time inside the tracker's calls
    (measured: the one score that depends on the machine)."""

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def score(tracker: str, sequences: list[Sequence], setup: EvalSetup) -> TrialScores:
    """Track every sequence with ``tracker`` and score the results."""
    results: dict[str, SequenceResult] = {}
    for seq in sequences:
        results[seq.name], _ = track_job(Job(tracker, seq), setup, lambda _frames: None)
    metrics = overall_metrics([sequence_metrics(s.name, list(results[s.name].boxes), list(s.gt))
                               for s in sequences])
    longterm = scoreable(sequences)
    lt_f = (float(outcomes_report(sequence_outcomes(results, longterm)).overall.f_score) if longterm
            else math.nan)
    frames = sum(len(s.frames) - 1 for s in sequences)
    seconds = sum(float(r.tracker_s[1:].sum()) for r in results.values())
    return TrialScores(float(metrics.sequence_mean.auc), lt_f, frames / seconds if seconds > 0 else 0.0)


def parse_weights(text: str | None) -> dict[str, float]:
    """``auc=1,fps=0.002`` → weights of the ``mix`` objective."""
    weights: dict[str, float] = {}
    for part in (p for p in (text or "").split(",") if p.strip()):
        name, sep, value = part.partition("=")
        name = name.strip()
        if not sep or name not in ("auc", "lt_f", "fps"):
            raise ConfigError(f"--weights {part!r}: expected auc=W, lt_f=W or fps=W")
        try:
            weights[name] = float(value)
        except ValueError:
            raise ConfigError(f"--weights {part!r}: {value!r} is not a number") from None
        if not (math.isfinite(weights[name]) and weights[name] >= 0):
            raise ConfigError(f"--weights {part!r}: a weight is a number of 0 or more (every score is "
                              "better higher)")
    if weights and not any(weights.values()):
        raise ConfigError(f"--weights {text!r}: at least one weight must be above 0")
    return weights


def check_objective(kind: str, weights: dict[str, float]) -> None:
    """A :class:`ConfigError` unless ``weights`` go with ``kind``: the mix needs them, and
    the other objectives have nothing to weigh."""
    if kind == "mix" and not weights:
        raise ConfigError("--objective mix needs --weights, e.g. auc=1,fps=0.002")
    if kind != "mix" and weights:
        raise ConfigError(f"--weights weighs the mix objective's scores; give --objective mix, or leave "
                          f"--weights out for --objective {kind}")


def objective(scores: TrialScores, kind: str, weights: dict[str, float]) -> float:
    """The value the search maximises."""
    check_objective(kind, weights)
    if kind == "mix":
        return sum(w * getattr(scores, name) for name, w in weights.items() if w)  # 0 × an unscored F is 0
    return float(getattr(scores, kind))
