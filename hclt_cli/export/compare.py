"""How closely a converted model's outputs follow onnxruntime's on the same inputs.

Two numbers per output, over every sample: the **worst cosine similarity** (does the
feature map point the same way — what the correlation head and the peak search care
about) and the **largest absolute difference** next to the reference's largest absolute
value (so 0.12 reads as small against 26.6). docs/rk3588.md has what the NanoTrack
builds measure.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

MIN_COSINE = {"fp16": 0.999, "int8": 0.95}
"""Worst cosine a build must reach to pass its check. fp16 is numerically transparent,
so anything below 0.999 is a broken conversion; int8 below 0.95 moves the score peak
often enough to cost accuracy (the ``normal`` quantiser on synthetic data gives 0.91)."""

ANALYSE_BELOW = 0.9999
"""A build whose worst cosine is below this parts from onnxruntime enough to ask the
toolkit which layer is to blame; above it there is nothing to find, and the analysis
costs seconds per network."""


@dataclass(frozen=True)
class Agreement:
    """One output of one model over all check samples."""

    output: str
    cosine_min: float
    max_abs_diff: float
    ref_max_abs: float
    samples: int


def agreement(
    output: str, reference: Sequence[np.ndarray], converted: Sequence[np.ndarray]
) -> Agreement:
    """Compare ``converted[i]`` with ``reference[i]`` for every sample ``i``."""
    if len(reference) != len(converted) or not reference:
        raise ValueError("need the same, non-zero number of reference and converted outputs")
    cosines, diffs, peaks = [], [], []
    for ref, got in zip(reference, converted, strict=True):
        if ref.shape != got.shape:
            raise ValueError(f"output {output}: shape {got.shape}, expected {ref.shape}")
        cosines.append(cosine(ref, got))
        diffs.append(float(np.abs(ref.astype(np.float64) - got).max()))
        peaks.append(float(np.abs(ref).max()))
    return Agreement(output, min(cosines), max(diffs), max(peaks), len(reference))


def cosine(reference: np.ndarray, converted: np.ndarray) -> float:
    """Cosine similarity of two arrays of the same size (1 for two zero arrays)."""
    a, b = reference.astype(np.float64).ravel(), converted.astype(np.float64).ravel()
    norms = np.linalg.norm(a) * np.linalg.norm(b)
    return float(a @ b / norms) if norms > 0 else float(np.array_equal(a, b))


def passes(agreements: Sequence[Agreement], precision: str) -> bool:
    """Whether every output reaches :data:`MIN_COSINE` for ``precision``."""
    return all(a.cosine_min >= MIN_COSINE[precision] for a in agreements)
