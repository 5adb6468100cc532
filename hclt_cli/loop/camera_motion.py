"""Camera-induced image motion, the observer's control input (paper §3.2, "In practice").

Corners on the background (outside the target box, with a margin) are followed from the
previous frame by LK; a robust similarity transform fitted to them (RANSAC) gives the
background's shift and scale change. What the TSO needs is the motion the camera causes
*at the target*: the transform applied to the target centre gives ``(vx, vy)``, and the
scale change applied to the target diagonal gives ``vs = d·(s − 1)``, all per frame.
The paper uses the median displacement for translation; the similarity fit reduces to
it for a pure pan and also handles zoom and roll, and RANSAC rejects the target's own
points and other movers just as the median does.

Work is done on a frame downscaled to at most ``WORK_WIDTH`` pixels wide: camera motion
is a global quantity and does not need full resolution.
"""

from __future__ import annotations

import cv2
import numpy as np

from hclt_cli.geometry import Box

WORK_WIDTH = 320


class CameraMotion:
    """Background flow between consecutive frames → camera-induced ``[vx, vy, vs]``."""

    def __init__(self, max_points: int = 80) -> None:
        self.max_points = max_points
        self._prev: np.ndarray | None = None
        self._scale = 1.0
        self.inliers = 0

    def reset(self) -> None:
        self._prev = None

    def estimate(self, frame: np.ndarray, target: Box, dt: float = 1.0) -> np.ndarray:
        """``[vx, vy, vs]`` between the previous call's frame and ``frame``, ``dt`` frames
        later, in full-frame pixels per frame: the motion between the two calls over
        ``dt``, since live input skips frames (the sampler's rate and blur rules, a
        tracker behind the camera) and the observer takes a velocity. Zeros on the first
        call or when the background has too few trackable corners. ``target`` is last
        frame's box, masked out of the background."""
        small, scale = _downscale(frame)
        prev, self._prev, prev_scale = self._prev, small, self._scale
        self._scale = scale
        self.inliers = 0
        if prev is None or prev.shape != small.shape or prev_scale != scale:
            return np.zeros(3)
        mask = np.full(prev.shape, 255, np.uint8)
        grown = target.with_size(target.w * 1.5, target.h * 1.5)
        x1, y1, x2, y2 = (int(round(v * scale)) for v in grown.xyxy())
        mask[max(y1, 0):max(y2, 0), max(x1, 0):max(x2, 0)] = 0
        p0 = cv2.goodFeaturesToTrack(prev, self.max_points, 0.01, 8, mask=mask)
        if p0 is None or len(p0) < 6:
            return np.zeros(3)
        p1, status, _ = cv2.calcOpticalFlowPyrLK(prev, small, p0, None, winSize=(15, 15), maxLevel=2)
        ok = status.ravel() == 1
        if ok.sum() < 6:
            return np.zeros(3)
        m, inliers = cv2.estimateAffinePartial2D(p0[ok], p1[ok], method=cv2.RANSAC, ransacReprojThreshold=1.0)
        if m is None:
            return np.zeros(3)
        self.inliers = int(inliers.sum())
        s = float(np.hypot(m[0, 0], m[1, 0]))
        cx, cy = target.cx * scale, target.cy * scale
        # The similarity applied to the centre written out: numpy's matrix product goes
        # through BLAS, whose kernels (and last bits) differ from CPU to CPU.
        vx = (m[0, 0] * cx + m[0, 1] * cy + m[0, 2] - cx) / scale
        vy = (m[1, 0] * cx + m[1, 1] * cy + m[1, 2] - cy) / scale
        return np.array([vx, vy, target.diag * (s - 1.0)]) / max(dt, 1.0)


def _downscale(frame: np.ndarray) -> tuple[np.ndarray, float]:
    gray = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    h, w = gray.shape
    if w <= WORK_WIDTH:
        return gray, 1.0
    scale = WORK_WIDTH / w
    return cv2.resize(gray, (WORK_WIDTH, int(round(h * scale))), interpolation=cv2.INTER_AREA), scale
