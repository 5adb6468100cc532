"""The SiamFC/Ocean post-processing of the point-head RDs (NanoTrack, LightTrack).

Both heads give, per cell of a square score map, a foreground score and the distances
from the cell to the four edges of the target's box. The box is read the pysot way:
each cell's score is penalised for the change of scale and aspect ratio its box would
make, blended with a cosine window that favours the search centre, and the best cell's
box moves the centre and, weighted by its score, the size (:func:`ocean_step`). The
detectors differ in their crops, their networks and how they blend the size, so they
share these pieces rather than a class.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hclt_cli.detectors.base import Frame

STRIDE = 16
"""Total stride of the backbone: one score cell per 16 crop pixels."""

MIN_SIDE = 10.0
"""Smallest box side the Ocean/pysot clip allows (pysot's ``_bbox_clip``)."""


@dataclass(frozen=True)
class PenaltyParams:
    """The three knobs of the SiamFC/Ocean post-processing.

    ``window_influence``: weight of the cosine window against the penalised score;
    raising it keeps the box near the search centre and ignores distractors further out,
    at the cost of losing fast motion. ``penalty_k``: how strongly a change of scale or
    aspect ratio relative to the given size is penalised. ``lr``: how much of the
    predicted size is taken per frame (scaled by the score); lower is smoother but lags.
    """

    window_influence: float
    penalty_k: float
    lr: float


def sigmoid(x: np.ndarray) -> np.ndarray:
    """Logistic function written with tanh, which cannot overflow for large logits."""
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def hanning_window(size: int) -> np.ndarray:
    """SiamFC's cosine window over a ``size``² score map, flattened row-major
    (``np.hanning``: zero at the map's edges)."""
    hann = np.hanning(size)
    return np.outer(hann, hann).ravel()


def decode_ltrb(ltrb: np.ndarray) -> np.ndarray:
    """Boxes ``(cx, cy, w, h)`` per score cell, in crop pixels relative to the crop
    centre, from a ``(4, S, S)`` map of distances ``(l, t, r, b)`` to the box edges.

    Cell ``(i, j)`` sits at ``((j − S//2)·16, (i − S//2)·16)`` from the centre. Returns
    an array ``(4, S·S)`` in row-major cell order.
    """
    size = ltrb.shape[-1]
    offsets = (np.arange(size, dtype=np.float32) - size // 2) * STRIDE
    px, py = np.meshgrid(offsets, offsets)
    left, top, right, bottom = ltrb.reshape(4, -1)
    x1, y1 = px.ravel() - left, py.ravel() - top
    x2, y2 = px.ravel() + right, py.ravel() + bottom
    return np.stack([(x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1])


@dataclass(frozen=True, slots=True)
class Peak:
    """The cell chosen by :func:`penalized_peak` and the terms that chose it."""

    index: int
    score: float
    """Raw classification score at the cell."""
    penalty: float
    """Scale/aspect penalty at the cell (1 = no change of shape)."""
    pscore: float
    """Penalised and windowed score at the cell: the maximum over the map."""


def penalized_peak(
    score: np.ndarray,
    boxes: np.ndarray,
    ref_size: tuple[float, float],
    window: np.ndarray,
    params: PenaltyParams,
    elapsed: int = 1,
) -> Peak:
    """Pick the cell the SiamFC/Ocean way (pysot's ``SiamRPNTracker.track``).

    ``score`` (S·S,) and ``boxes`` (4, S·S) as from :func:`decode_ltrb`; ``ref_size`` is
    the given target size in crop pixels. Each cell's score is multiplied by
    ``exp(−(r_c·s_c − 1)·k)``, where ``s_c`` and ``r_c`` (≥ 1) measure the change of
    scale and of aspect ratio from ``ref_size``, then blended with the cosine window.

    The penalty is a prior on one frame's change of shape. ``elapsed`` frames after
    ``ref_size`` was this detector's own estimate (in the hybrid the FD keeps the size
    meanwhile) the change is penalised as that many frames of its ``elapsed``-th root:
    with the one-frame penalty, a target that had shrunk or turned over a run of FD
    frames lost to a cell that kept the old shape at a lower score, whose low confidence
    then kept the old size in the track too.
    """
    ref_w, ref_h = ref_size
    scale_change = _change(_sz(boxes[2], boxes[3]) / _sz(ref_w, ref_h))
    ratio_change = _change((ref_w / ref_h) / (boxes[2] / boxes[3]))
    penalty = np.exp(-((ratio_change * scale_change) ** (1.0 / elapsed) - 1.0) * params.penalty_k)
    pscore = penalty * score * (1.0 - params.window_influence) + window * params.window_influence
    best = int(np.argmax(pscore))
    return Peak(best, float(score[best]), float(penalty[best]), float(pscore[best]))


def _change(ratio: np.ndarray | float) -> np.ndarray:
    return np.maximum(ratio, 1.0 / ratio)


def _sz(w: np.ndarray | float, h: np.ndarray | float) -> np.ndarray | float:
    pad = (w + h) * 0.5
    return np.sqrt((w + pad) * (h + pad))


def clip_state(
    cx: float, cy: float, w: float, h: float, frame: Frame
) -> tuple[float, float, float, float]:
    """pysot/Ocean's clip of the tracker state: the centre inside ``[0, W]×[0, H]``, each
    side in ``[10, W]`` resp. ``[10, H]``; returned as Python floats (boxes never carry
    numpy scalars)."""
    frame_h, frame_w = frame.shape[:2]
    return (
        float(min(max(cx, 0.0), frame_w)),
        float(min(max(cy, 0.0), frame_h)),
        float(min(max(w, MIN_SIDE), frame_w)),
        float(min(max(h, MIN_SIDE), frame_h)),
    )


@dataclass(frozen=True, slots=True)
class OceanStep:
    """What the penalised peak of one search says about the target."""

    peak: Peak
    shift: np.ndarray
    """``(dx, dy, w, h)`` of the peak's box in frame pixels: the centre's move from the
    search centre and the predicted size, in the maps' dtype."""
    lr: float
    """How much of the predicted size to take: the score-weighted ``params.lr``."""


def ocean_step(
    score: np.ndarray,
    boxes: np.ndarray,
    size: tuple[float, float],
    scale: float,
    window: np.ndarray,
    params: PenaltyParams,
    elapsed: int,
) -> OceanStep:
    """The peak of ``score``/``boxes`` (as for :func:`penalized_peak`) for a target of
    ``size`` frame pixels seen at ``scale`` crop pixels per frame pixel.

    ``elapsed`` frames since ``size`` was this detector's own estimate spread the shape
    penalty over them (:func:`penalized_peak`) and compound the smoothing rate as that
    many steps of it would: ``1 − (1 − rate)^elapsed``.
    """
    peak = penalized_peak(score, boxes, (size[0] * scale, size[1] * scale), window, params, elapsed)
    lr = 1.0 - (1.0 - peak.penalty * peak.score * params.lr) ** elapsed
    return OceanStep(peak, boxes[:, peak.index] / scale, lr)
