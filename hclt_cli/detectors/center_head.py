"""What the OSTrack-family RDs share: ImageNet-normalised RGB crops and the centre head.

ViTTrack and LightFC were both trained in the OSTrack test harness: square crops of side
``ceil(sqrt(w·h)·factor)`` (2 for the template, 4 for the search), black outside the
frame, RGB with ImageNet mean and std; a head that gives, per cell of a 16×16 map, a
score, the box size as a fraction of the search crop and the sub-cell offset of its
centre. The box is read at the arg-max of the score multiplied by a centred Hann window,
with no shape penalty and no size smoothing, and clipped to the frame with a margin. The
two detectors differ only in their networks (one graph, or a backbone and heads) and in
the clip margin.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from hclt_cli.detectors.base import Frame
from hclt_cli.geometry import Box

MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)


def centred_hann(size: int) -> np.ndarray:
    """OSTrack's ``hann2d(centered=True)``: ``0.5·(1 − cos(2π(i + 1)/(size + 1)))`` per
    axis, which unlike ``np.hanning`` never reaches zero on the map."""
    hann = 0.5 * (1.0 - np.cos(2.0 * np.pi * np.arange(1, size + 1) / (size + 1)))
    return np.outer(hann, hann).astype(np.float32)


def clip_box(x: float, y: float, w: float, h: float, frame: Frame, margin: float) -> Box:
    """OSTrack's ``clip_box(margin)``: corners inside the frame with ``margin`` pixels of
    the box kept in view, sides at least ``margin``."""
    frame_h, frame_w = frame.shape[:2]
    x1 = min(max(0.0, x), frame_w - margin)
    y1 = min(max(0.0, y), frame_h - margin)
    x2 = min(max(margin, x + w), frame_w)
    y2 = min(max(margin, y + h), frame_h)
    return Box(x1, y1, max(margin, x2 - x1), max(margin, y2 - y1))


def _blob_params() -> cv2.dnn.Image2BlobParams:
    """``(x/255 − mean)/std`` on RGB, written as OpenCV's ``(x − 255·mean)·1/(255·std)``
    so one C++ pass does the channel swap, the normalisation and the NCHW layout (about
    twenty times faster than the same in numpy)."""
    params = cv2.dnn.Image2BlobParams()
    params.mean = (*(255.0 * MEAN).tolist(), 0.0)
    params.scalefactor = (*(1.0 / (255.0 * STD)).tolist(), 0.0)
    params.swapRB = True
    params.ddepth = cv2.CV_32F
    return params


_BLOB = _blob_params()


def normalise(crop: np.ndarray) -> np.ndarray:
    """BGR ``uint8`` crop → RGB float32 NCHW with ImageNet mean/std."""
    return cv2.dnn.blobFromImageWithParams(crop, _BLOB)


@dataclass(frozen=True, slots=True)
class HeadPeak:
    """The box the centre head gives, in image pixels, and the scores that chose it."""

    cx: float
    cy: float
    w: float
    h: float
    score: float
    """Raw score at the chosen cell."""
    windowed: float
    """Score × window there: what chose the cell."""
    peak: float
    """Raw maximum of the score map."""


def decode(score: np.ndarray, size: np.ndarray, offset: np.ndarray, window: np.ndarray,
           center: tuple[float, float], side: float) -> HeadPeak:
    """The centre head's box for a search crop of ``side`` pixels around ``center``.

    ``score`` (S, S), ``size`` and ``offset`` (2, S, S): the maps of one search, the
    sizes as fractions of the crop, the offsets in cells. The cell is the arg-max of
    ``score·window``; its centre ``(col + off_x, row + off_y)/S`` and size are fractions
    of the crop, scaled by ``side`` and placed around ``center``."""
    windowed = score * window
    row, col = np.unravel_index(int(np.argmax(windowed)), windowed.shape)
    cells = score.shape[0]
    cx = (col + float(offset[0, row, col])) / cells * side + center[0] - side / 2
    cy = (row + float(offset[1, row, col])) / cells * side + center[1] - side / 2
    return HeadPeak(float(cx), float(cy), float(size[0, row, col]) * side, float(size[1, row, col]) * side,
                    float(score[row, col]), float(windowed[row, col]), float(score.max()))
