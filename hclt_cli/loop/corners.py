"""The strongest FAST corners of an image, at a fraction of the cost of finding them all.

The distracted search keeps only the strongest corners of each frame it evaluates, and
on a textured frame FAST at its configured threshold finds thousands, each a Python
object, to keep a hundred. A higher threshold gives the same strongest corners, exactly:

- OpenCV's FAST scores a corner by the highest threshold it would still pass, so the
  score does not depend on the threshold it was found at, and a corner is found at
  threshold ``T`` when its score is at least ``T``;
- non-maximum suppression drops a corner only for a neighbouring corner of a higher
  score, which passes every threshold the dropped one passes.

So the corners found at ``T`` are those found at the configured threshold with a score of
at least ``T``, in the same scan order; when at least ``limit`` of them are in the mask,
the ``limit`` strongest (ties in scan order) are the same, ties at the last place
included. :class:`StrongestCorners` tries a threshold guessed from the last image (the
search's frames follow one another), and runs the configured one only when the guess
leaves too few.
"""

from __future__ import annotations

import cv2
import numpy as np

GUESS_FRACTION = 0.8
"""The threshold tried first, as a fraction of the last image's ``limit``-th strongest
score: low enough that the next frame of the same scene usually still has ``limit``
corners above it, high enough to skip most of the weak ones."""


class StrongestCorners:
    """The ``limit`` strongest FAST corners (non-maximum suppressed) at ``threshold``."""

    def __init__(self, threshold: int) -> None:
        self.threshold = threshold
        self._fast = cv2.FastFeatureDetector.create(threshold, nonmaxSuppression=True)
        self._guess = threshold
        """The threshold to try first on the next image."""

    def find(self, gray: np.ndarray, mask: np.ndarray | None, limit: int) -> np.ndarray:
        """Corner positions ``(n, 2)``, ``n <= limit``, strongest first, ties in scan order:
        the same as FAST at the configured threshold would give."""
        found = self._detect(gray, mask, self._guess)
        if len(found[1]) < limit and self._guess > self.threshold:
            found = self._detect(gray, mask, self.threshold)
        points, scores = found
        order = np.argsort(-scores, kind="stable")[:limit]
        full = len(order) == limit
        self._guess = max(self.threshold, int(GUESS_FRACTION * scores[order[-1]])) if full else self.threshold
        return points[order]

    def _detect(self, gray: np.ndarray, mask: np.ndarray | None, threshold: int) -> tuple[np.ndarray, np.ndarray]:
        self._fast.setThreshold(threshold)
        keypoints = self._fast.detect(gray, mask)
        scores = np.fromiter((kp.response for kp in keypoints), np.float64, len(keypoints))
        if not keypoints:
            return np.empty((0, 2), np.float32), scores
        return np.asarray(cv2.KeyPoint.convert(keypoints), np.float32).reshape(-1, 2), scores
