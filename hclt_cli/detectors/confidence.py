"""What a detector's score means: one calibrated confidence for every detector.

Each network scores its peak on a scale of its own. ViTTrack gives about 0.7 on its
target and 0.3 on background; NanoTrack's softmax and FEAR-XS's sigmoid stay above 0.9
on both, and only their logits tell them apart; KCF's correlation peak depends on the
texture of the patch. A loop whose thresholds (a loss, a hand-over, a doubt) are written
for one of those scales fails silently with the others.

So every detector also reports a **confidence**: the probability that its box is right,
as a logistic function of the evidence it has (the logit of a Siamese network's peak, the
log of KCF's peak-to-sidelobe ratio)::

    confidence = 1 / (1 + exp(−(evidence − center) / width))

``center`` is the evidence at which a box is as likely right as wrong and ``width`` how
quickly the odds change with it. Both are measured per model by logistic regression on
real sequences (``benchmarks/score_calibration.py``: for a Siamese RD, "right" is IoU >
0.5 with the ground truth, an absent target counting as wrong; for the FD, an IoU of at
least 0.6 with what the RD finds on the same frame), so they describe the model, not a
sequence: two numbers per model, fitted on thousands of frames. Calibrating on each run
instead (say, from its first frames) ranks good against bad frames worse than the raw
score does, because it maps a sequence whose target scores low from the start onto the
same scale as an easy one (``docs/design-choices.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

LOGIT_LIMIT = 30.0
"""Logits are clipped to ±this: float64 probabilities closer to 0 or 1 than
``exp(−30)`` carry no more information than rounding."""


def logit(p: float) -> float:
    """``log(p / (1 − p))``, clipped to ±:data:`LOGIT_LIMIT` (0 and 1 included)."""
    if p <= 0.0:
        return -LOGIT_LIMIT
    if p >= 1.0:
        return LOGIT_LIMIT
    return min(max(math.log(p / (1.0 - p)), -LOGIT_LIMIT), LOGIT_LIMIT)


@dataclass(frozen=True, slots=True)
class ScoreScale:
    """The logistic map from a detector's evidence to its confidence."""

    center: float
    """Evidence at which the confidence is 0.5."""
    width: float
    """Evidence per unit of log-odds (> 0): larger is a flatter, less decisive scale."""

    def __post_init__(self) -> None:
        if not self.width > 0:
            raise ValueError(f"ScoreScale width must be > 0, got {self.width}")

    def __call__(self, evidence: float) -> float:
        z = (evidence - self.center) / self.width
        if z >= 0:
            return 1.0 / (1.0 + math.exp(-z))
        e = math.exp(z)
        return e / (1.0 + e)
