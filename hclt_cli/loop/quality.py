"""Tracking quality and the LOST/NORMAL hysteresis (paper §3.4.1).

Instantaneous quality, three factors multiplied so that any one of them can veto::

    Q_inst = clip(c_det / θ_p, 0, 1) · (1 + H_k) / 2 · exp(λ · min(Δr_f, 0))

``c_det`` is the detector's calibrated confidence (:attr:`Detection.confidence`, one
scale for every detector), ``H_k`` ∈ [0, 1] the Bhattacharyya similarity of the
box's colour histogram to the initial template's, and ``Δr_f = r_f(k) − r_f(k − τ_r)`` the
change in feature-point retention (only losses are penalised). Smoothed::

    Q_t = β·Q_{t−1} + (1 − β)·Q_inst,   Q_0 = 1,   Q_t ≥ a floor during the warm-up frames

and a state machine on ``Q_inst``: NORMAL → LOST after ``N_bad`` consecutive frames with
``Q_inst < θ_bad``; LOST → NORMAL after ``M_good`` consecutive frames with
``Q_inst ≥ θ_good``. Everything here is pure arithmetic on numbers handed in, so each
formula can be pinned by a test with hand-computed values.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

import cv2
import numpy as np

from hclt_cli.geometry import Box
from hclt_cli.params import HysteresisParams, QualityParams


class TrackState(str, Enum):
    NORMAL = "NORMAL"
    LOST = "LOST"


@dataclass(frozen=True, slots=True)
class QualityTerms:
    """Every term of one frame's quality, kept for the per-frame record."""

    c_term: float
    """``clip(c_det/θ_p, 0, 1)``."""
    h_term: float
    """``(1 + H_k)/2``."""
    rf_term: float
    """``exp(λ·min(Δr_f, 0))``."""
    q_inst: float
    q_t: float


def instantaneous_quality(c_det: float, h_k: float, delta_rf: float, theta_p: float,
                          lam: float) -> tuple[float, float, float, float]:
    """``(Q_inst, c_term, h_term, rf_term)`` for one frame."""
    c_term = min(max(c_det / theta_p, 0.0), 1.0)
    h_term = (1.0 + min(max(h_k, 0.0), 1.0)) / 2.0
    rf_term = math.exp(lam * min(delta_rf, 0.0))
    return c_term * h_term * rf_term, c_term, h_term, rf_term


class QualityScore:
    """``Q_inst`` and its EMA ``Q_t`` with the warm-up floor."""

    def __init__(self, params: QualityParams) -> None:
        self.params = params
        self.q_t = params.q0
        self.frames = 0

    def reset(self) -> None:
        self.q_t = self.params.q0
        self.frames = 0

    def restart(self, quality: float) -> None:
        """A new track starts here (LOST → NORMAL, or a recovery hand-back): ``Q_t``
        restarts from the quality that confirmed it. Carried over, the loss's low values
        would keep the confidence under the long-term threshold for the first frames
        back on the target (β = 0.8: five frames from 0.2 to 0.5). NaN leaves it alone."""
        if not math.isnan(quality):
            self.q_t = quality

    @property
    def warming_up(self) -> bool:
        return self.frames <= self.params.warmup_frames

    def step(self, c_det: float, h_k: float, delta_rf: float) -> QualityTerms:
        p = self.params
        self.frames += 1
        q_inst, c_term, h_term, rf_term = instantaneous_quality(c_det, h_k, delta_rf, p.theta_p, p.lam)
        self.q_t = p.beta * self.q_t + (1.0 - p.beta) * q_inst
        if self.warming_up:
            self.q_t = max(self.q_t, p.warmup_floor)
        return QualityTerms(c_term, h_term, rf_term, q_inst, self.q_t)


class Hysteresis:
    """LOST/NORMAL from runs of bad or good ``Q_inst``; the asymmetry (``N_bad`` = 8 >
    ``M_good`` = 3) stops the state from flickering at the boundary."""

    def __init__(self, params: HysteresisParams) -> None:
        self.params = params
        self.state = TrackState.NORMAL
        self.bad_run = 0
        self.good_run = 0

    def reset(self) -> None:
        self.state = TrackState.NORMAL
        self.bad_run = self.good_run = 0

    def step(self, q_inst: float, counting: bool = True) -> TrackState:
        """Advance on one frame's ``Q_inst``; ``counting=False`` (warm-up) holds the state."""
        p = self.params
        if not counting:
            return self.state
        if self.state is TrackState.NORMAL:
            self.bad_run = self.bad_run + 1 if q_inst < p.theta_bad else 0
            if self.bad_run >= p.n_bad:
                self.state, self.bad_run, self.good_run = TrackState.LOST, 0, 0
        else:
            self.good_run = self.good_run + 1 if q_inst >= p.theta_good else 0
            if self.good_run >= p.m_good:
                self.state, self.bad_run, self.good_run = TrackState.NORMAL, 0, 0
        return self.state


class AppearanceReference:
    """How much the target resembles its initial template while the track is sure of it:
    the median ``H_k`` of the last ``window`` confident frames.

    A hand-over — the sweep or the recovery moving the track to a new place — is only as
    good as the proof that the new place holds the target. The RD's confidence alone does
    not prove it: a similar object (another person, another car) scores as high. Its
    colours usually do not match as well, so a new place must also reach ``ratio`` of the
    similarity the target itself showed (:meth:`test`). Relative to the track, not
    absolute, because targets differ in how closely they keep their first appearance."""

    def __init__(self, ratio: float, window: int = 50) -> None:
        self.ratio = ratio
        self._values: deque[float] = deque(maxlen=window)

    def reset(self) -> None:
        self._values.clear()

    def add(self, h_k: float) -> None:
        """A confident frame's ``H_k``."""
        self._values.append(h_k)

    @property
    def level(self) -> float:
        """The reference ``H_k`` (0 before any confident frame: nothing to hold a place to)."""
        return statistics.median(self._values) if self._values else 0.0

    def test(self, histogram: HistogramSimilarity, ratio: float | None = None) -> Callable[[np.ndarray, Box], bool]:
        """A check of new places against the reference as it is now: true when the box's
        ``H_k`` in that frame reaches ``ratio`` (default: the reference's own) of it. The
        level is frozen in the check, so a search thread can use it while the loop goes
        on."""
        floor = (self.ratio if ratio is None else ratio) * self.level

        def looks_like_target(frame: np.ndarray, box: Box) -> bool:
            return histogram.similarity(frame, box) >= floor

        return looks_like_target


HIST_SIDE = 32
"""Boxes are subsampled to about this many pixels per side before the histogram: a colour
distribution does not need every pixel, and large targets then cost the same as small."""


class HistogramSimilarity:
    """``H_k``: Bhattacharyya similarity (1 − OpenCV's Bhattacharyya distance) between the
    HSV histogram inside the box and the one taken at init. Computed on the box interior
    only, so a few background pixels at the edges do not dominate small targets."""

    def __init__(self, params: QualityParams) -> None:
        self.bins = list(params.hist_bins)
        self.template: np.ndarray | None = None

    def set_template(self, frame: np.ndarray, box: Box) -> None:
        self.template = self._hist(frame, box)

    def similarity(self, frame: np.ndarray, box: Box) -> float:
        """``H_k``; 1 when the init box was too small to give a histogram (no evidence
        either way), 0 when the current box has left the image."""
        if self.template is None:
            return 1.0
        return self.similarity_to(self.template, frame, box)

    def similarity_to(self, template: np.ndarray, frame: np.ndarray, box: Box) -> float:
        """The similarity of the box to another ``template`` (another target's), as
        ``H_k`` is to this one's; 0 when the box has left the image."""
        hist = self._hist(frame, box)
        if hist is None:
            return 0.0
        return 1.0 - float(cv2.compareHist(template, hist, cv2.HISTCMP_BHATTACHARYYA))

    def _hist(self, frame: np.ndarray, box: Box) -> np.ndarray | None:
        h, w = frame.shape[:2]
        inner = box.with_size(box.w * 0.8, box.h * 0.8).clipped(w, h)
        x1, y1, x2, y2 = (int(round(v)) for v in inner.xyxy())
        if x2 - x1 < 2 or y2 - y1 < 2:
            return None
        step = max(1, max(x2 - x1, y2 - y1) // HIST_SIDE)
        patch = cv2.cvtColor(decimated(frame, (x1, y1, x2, y2), step), cv2.COLOR_BGR2HSV)
        hist = cv2.calcHist([patch], [0, 1, 2], None, self.bins, [0, 180, 0, 256, 0, 256])
        cv2.normalize(hist, hist, 1.0, 0.0, cv2.NORM_L1)
        return hist


def decimated(frame: np.ndarray, region: tuple[int, int, int, int], step: int) -> np.ndarray:
    """``frame[y1:y2:step, x1:x2:step]`` as a contiguous array. Where the region widened to
    whole steps still lies in the frame, OpenCV's nearest-neighbour resize by exactly
    ``1/step`` picks the same pixels (output pixel ``i`` is region pixel ``i·step``) in
    less time than numpy's strided copy, which the histogram of every box paid."""
    x1, y1, x2, y2 = region
    if step > 1:
        cols, rows = -(-(x2 - x1) // step), -(-(y2 - y1) // step)
        right, bottom = x1 + cols * step, y1 + rows * step
        if right <= frame.shape[1] and bottom <= frame.shape[0]:
            return cv2.resize(frame[y1:bottom, x1:right], (cols, rows), interpolation=cv2.INTER_NEAREST)
    return np.ascontiguousarray(frame[y1:y2:step, x1:x2:step])
