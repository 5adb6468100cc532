"""Feature points: HCLT's feedforward channel (paper §3.3) and the retention ratio ``r_f``
(paper §3.4.1).

Each frame, FAST corners taken on the target in the previous frame are followed into the
current frame by pyramidal Lucas–Kanade (15×15 window). Two things come out of them:

- the **flow centre**: the previous box centre moved by the median displacement of the
  surviving points. It corrects FD detections, ``c = (1−η)·c_FD + η·c_flow``, when at
  least ``M_min`` points survive. (The paper leaves open how the offset is measured; the
  median shift of the points applied to the previous box is used because it does not
  depend on where on the target the corners happen to sit, unlike a centroid-to-centre
  offset, and a median ignores the few points that slid onto the background.)
- the **retention ratio** ``r_f = min(1, M / M_avg)``, with ``M`` the points that survive
  *and* land inside the box finally reported for this frame, and ``M_avg`` the mean of
  the last ``K`` such counts (the current one included, as in the paper). When the box
  drifts off the target or the target is occluded, the points stop landing in it and
  ``r_f`` drops.

Cost is kept independent of the frame size: all work happens on a gray crop three box
sizes wide around the box, decimated so that the box is at most about ``TARGET_SIDE``
pixels across (a large target has plenty of corners at that scale, and LK's cost grows
with the crop area). The crop stays where it is while the box stays well inside it, so
each frame is cut and converted to gray once, for LK and for the next frame alike; new
FAST corners are looked for only when fewer than ``REFILL`` of ``M_max`` points survive
(the strongest corners of a target are the ones LK keeps, so re-detecting them every
frame finds the same points again). LK is seeded with the observer's predicted motion.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from hclt_cli.geometry import Box
from hclt_cli.params import FeedforwardParams, QualityParams

TARGET_SIDE = 48.0
"""Largest side, in working pixels, of the target in the feature-point crops."""
REGION_FACTOR = 3.0
"""The crop spans this many box sizes around the previous box: room for the motion."""
KEEP_FACTOR = 2.0
"""The crop is kept for the next frame while the box grown this many times still fits in
it (and the decimation step is unchanged): the motion keeps room on every side."""
REFILL = 0.5
"""New corners are detected when fewer than this share of ``M_max`` points survive."""


@dataclass(frozen=True, slots=True)
class PointFlow:
    """Where last frame's target points went in this frame."""

    points: np.ndarray
    """Surviving points' positions in the current frame, shape (n, 2), image coordinates."""
    flow_center: tuple[float, float] | None
    """Previous box centre + median displacement; None with fewer than ``M_min`` points."""
    tracked: int
    """Points that were followed (before the inside-the-box test)."""


@dataclass(frozen=True, slots=True)
class Retention:
    """The retention terms of one frame, for the quality score and the record."""

    m: int
    m_avg: float
    r_f: float
    delta_rf: float


@dataclass(frozen=True, slots=True)
class _Patch:
    """A gray, possibly downscaled crop of a frame, and how it maps to the frame."""

    gray: np.ndarray
    region: tuple[int, int, int, int]
    """x1, y1, x2, y2 of the crop in the frame."""
    step: int
    """Image pixels per patch pixel (decimation step)."""

    def to_patch(self, points: np.ndarray) -> np.ndarray:
        return ((points - np.array(self.region[:2], np.float32)) / self.step).astype(np.float32)

    def to_image(self, points: np.ndarray) -> np.ndarray:
        return points * self.step + np.array(self.region[:2], np.float32)

    def same_region(self, frame: np.ndarray) -> np.ndarray:
        """The same crop of another frame, gray and subsampled like this one."""
        return _gray(frame, self.region, self.step)


def _gray(frame: np.ndarray, region: tuple[int, int, int, int], step: int) -> np.ndarray:
    """``frame[y1:y2:step, x1:x2:step]`` in gray: the decimation is a nearest-neighbour
    resize of the crop, which OpenCV does in place of numpy's much slower strided copy."""
    x1, y1, x2, y2 = region
    crop = frame[y1:y2, x1:x2]
    if step > 1:  # with a scale of exactly 1/step, pixel i is crop pixel i·step
        crop = cv2.resize(crop, (0, 0), fx=1.0 / step, fy=1.0 / step, interpolation=cv2.INTER_NEAREST)
    return crop if crop.ndim == 2 else cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY)


def _step(box: Box) -> int:
    """The decimation step that brings ``box`` to at most ``TARGET_SIDE`` pixels."""
    return max(1, int(np.ceil(max(box.w, box.h) / TARGET_SIDE)))


def _patch(frame: np.ndarray, box: Box) -> _Patch | None:
    """The crop of ``frame`` around ``box`` that the points live in (None if degenerate).
    Large targets are subsampled by an integer step (plain decimation: cheaper than a
    resize, and corners and LK do not need anti-aliasing at this scale)."""
    h, w = frame.shape[:2]
    region = box.with_size(box.w * REGION_FACTOR, box.h * REGION_FACTOR).clipped(w, h)
    x1, y1, x2, y2 = (int(v) for v in np.round(region.xyxy()))
    if x2 - x1 < 8 or y2 - y1 < 8:
        return None
    step = _step(box)
    return _Patch(_gray(frame, (x1, y1, x2, y2), step), (x1, y1, x2, y2), step)


def _still_fits(patch: _Patch, box: Box, frame: np.ndarray) -> bool:
    """Whether ``patch``'s region can serve ``box`` too (see :data:`KEEP_FACTOR`)."""
    if _step(box) != patch.step:
        return False
    h, w = frame.shape[:2]
    x1, y1, x2, y2 = patch.region
    bx1, by1, bx2, by2 = box.with_size(box.w * KEEP_FACTOR, box.h * KEEP_FACTOR).clipped(w, h).xyxy()
    return x1 <= bx1 and y1 <= by1 and bx2 <= x2 and by2 <= y2


class FeaturePoints:
    """FAST corners on the target, followed by LK from frame to frame."""

    def __init__(self, params: FeedforwardParams, quality: QualityParams) -> None:
        self.params = params
        self.fast = cv2.FastFeatureDetector.create(params.fast_threshold, nonmaxSuppression=True)
        self.lk: dict[str, Any] = {
            "winSize": (params.lk_window, params.lk_window),
            "maxLevel": params.lk_levels,
            "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 10, 0.03),
        }
        # With an interval > 1 the points run on fewer frames: the windows shrink by it,
        # to span about as many frames as when they run on every frame.
        every = params.interval
        self._counts: deque[int] = deque(maxlen=max(1, math.ceil(quality.rf_window / every)))
        self._rf_history: deque[float] = deque(maxlen=max(1, round(quality.rf_lookback / every)) + 1)
        self._points = np.empty((0, 2), np.float32)
        self._box: Box | None = None
        self._prev: _Patch | None = None
        self._followed: _Patch | None = None
        """The last frame :meth:`follow` looked at, in the previous crop (for :meth:`settle`)."""

    def reset(self, frame: np.ndarray, box: Box) -> None:
        """Start over on ``box`` (init or after a recovery): fresh points, empty history."""
        self._counts.clear()
        self._rf_history.clear()
        self.hold(frame, box)

    def follow(self, frame: np.ndarray, expected_shift: tuple[float, float] = (0.0, 0.0)) -> PointFlow:
        """Track the points of the frame they were last taken on into ``frame``.
        ``expected_shift`` (the observer's predicted motion since then, image pixels)
        seeds LK, so that fast but predictable motion is followed without extra pyramid
        levels."""
        prev, box = self._prev, self._box
        if prev is None or box is None or len(self._points) == 0:
            return PointFlow(np.empty((0, 2), np.float32), None, 0)
        gray = prev.same_region(frame)
        self._followed = _Patch(gray, prev.region, prev.step)
        p0 = prev.to_patch(self._points).reshape(-1, 1, 2)
        guess = p0 + np.array(expected_shift, np.float32) / prev.step
        p1, status, _ = cv2.calcOpticalFlowPyrLK(prev.gray, gray, p0, guess, flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
                                                 **self.lk)
        ok = status.ravel() == 1
        if self.params.fb_max_error > 0:
            back, status_back, _ = cv2.calcOpticalFlowPyrLK(gray, prev.gray, p1, p0.copy(),
                                                            flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **self.lk)
            error = np.linalg.norm((p0 - back).reshape(-1, 2), axis=1) * prev.step
            ok &= (status_back.ravel() == 1) & (error < self.params.fb_max_error)
        moved = prev.to_image(p1.reshape(-1, 2)[ok])
        n = int(ok.sum())
        flow_center = None
        if n >= self.params.m_min:
            shift = _median_rows(moved - self._points[ok])
            flow_center = (box.cx + float(shift[0]), box.cy + float(shift[1]))
        return PointFlow(moved, flow_center, n)

    def settle(self, frame: np.ndarray, box: Box, flow: PointFlow) -> Retention:
        """Count the survivors inside the frame's final ``box``, update ``r_f``, and take
        the points for the next frame (survivors inside the box, topped up with new
        corners to ``M_max``)."""
        inside = _inside(flow.points, box) if len(flow.points) else np.zeros(0, bool)
        m = int(inside.sum())
        self._counts.append(m)
        m_avg = float(sum(self._counts)) / len(self._counts)
        r_f = min(1.0, m / m_avg) if m_avg > 0 else 1.0
        self._rf_history.append(r_f)
        full = len(self._rf_history) == self._rf_history.maxlen
        delta = r_f - self._rf_history[0] if full else 0.0
        self._take(frame, box, flow.points[inside], self._followed)
        self._followed = None
        return Retention(m, m_avg, r_f, delta)

    def hold(self, frame: np.ndarray, box: Box) -> None:
        """Take fresh points on ``box`` without counting this frame (feedforward off, or
        tracking restarts here)."""
        self._take(frame, box, np.empty((0, 2), np.float32))

    def _take(self, frame: np.ndarray, box: Box, keep: np.ndarray, followed: _Patch | None = None) -> None:
        """The points for the next frame: ``keep``, topped up to ``M_max`` with the
        strongest new FAST corners of the box interior when fewer than ``REFILL`` of it
        are left. ``followed``: this frame's gray crop from :meth:`follow`, reused when the
        box still fits in it."""
        self._box = box
        if followed is not None and _still_fits(followed, box, frame):
            patch: _Patch | None = followed
        else:
            patch = _patch(frame, box)
        self._prev = patch
        self._points = keep.astype(np.float32)[: self.params.m_max]
        room = self.params.m_max - len(self._points)
        if patch is None or len(self._points) >= REFILL * self.params.m_max:
            return
        m = self.params.inner_margin
        inner = patch.to_patch(np.array(box.with_size(box.w * (1 - 2 * m), box.h * (1 - 2 * m)).xyxy(),
                                        np.float32).reshape(2, 2))
        (ix1, iy1), (ix2, iy2) = np.clip(np.round(inner), 0, [patch.gray.shape[1], patch.gray.shape[0]]).astype(int)
        if ix2 - ix1 < 7 or iy2 - iy1 < 7:
            return
        keypoints = self.fast.detect(patch.gray[iy1:iy2, ix1:ix2], None)
        if not keypoints:
            return
        keypoints = sorted(keypoints, key=lambda kp: -kp.response)[: room + len(keep)]
        new = patch.to_image(np.array([kp.pt for kp in keypoints], np.float32) + np.array([ix1, iy1], np.float32))
        if len(keep):
            far = np.min(np.linalg.norm(new[:, None] - keep[None], axis=2), axis=1) > 2.0
            new = new[far]
        self._points = np.vstack([self._points, new[:room]]).astype(np.float32)

    @property
    def points(self) -> np.ndarray:
        """The points that will be followed into the next frame (for drawing)."""
        return self._points


def _median_rows(values: np.ndarray) -> np.ndarray:
    """``np.median(values, axis=0)`` of an (n, 2) array, without its generic machinery
    (which cost more than the rest of the flow centre)."""
    ordered = np.sort(values, axis=0)
    n = len(ordered)
    return (ordered[(n - 1) // 2] + ordered[n // 2]) / 2


def _inside(points: np.ndarray, box: Box) -> np.ndarray:
    x1, y1, x2, y2 = box.xyxy()
    return (points[:, 0] >= x1) & (points[:, 0] <= x2) & (points[:, 1] >= y1) & (points[:, 1] <= y2)
