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

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from hclt_cli.detectors.base import Frame
from hclt_cli.detectors.confidence import ScoreScale, logit
from hclt_cli.detectors.crops import ostrack_crop, ostrack_side
from hclt_cli.detectors.siamese import Found, SiameseRD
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
    so one C++ pass does the channel swap, the normalisation and the NCHW layout, much
    faster than the same steps in numpy."""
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
           center: tuple[float, float], side: float, size_side: float | None = None) -> HeadPeak:
    """The centre head's box for a search crop of ``side`` pixels around ``center``.

    ``score`` (S, S), ``size`` and ``offset`` (2, S, S): the maps of one search, the
    sizes as fractions of ``size_side`` (the crop, unless the crop is narrower than the
    one the head was trained on: then that one's side), the offsets in cells. The cell is
    the arg-max of ``score·window``; its centre ``(col + off_x, row + off_y)/S`` is a
    fraction of the crop, scaled by ``side`` and placed around ``center``."""
    windowed = score * window
    row, col = np.unravel_index(int(np.argmax(windowed)), windowed.shape)
    cells = score.shape[0]
    sizes = side if size_side is None else size_side
    cx = (col + float(offset[0, row, col])) / cells * side + center[0] - side / 2
    cy = (row + float(offset[1, row, col])) / cells * side + center[1] - side / 2
    return HeadPeak(float(cx), float(cy), float(size[0, row, col]) * sizes, float(size[1, row, col]) * sizes,
                    float(score[row, col]), float(windowed[row, col]), float(score.max()))


class CentreHeadRD(SiameseRD[int]):
    """An OSTrack-family RD: the template and search crops and the centre head's decoding.

    A subclass embeds the template in :meth:`init` (from :meth:`_template_crop`) and runs
    its networks in :meth:`_infer`, which returns the score, size and offset maps. The
    geometry the search crop hands to the decoding is the crop's side in frame pixels.
    """

    TEMPLATE_FACTOR, TEMPLATE_SIZE = 2.0, 128
    SEARCH_FACTOR, SEARCH_SIZE = 4.0, 256

    def __init__(self, name: str, score_scale: ScoreScale, *, map_size: int, clip_margin: float) -> None:
        super().__init__(name, score_scale)
        self._map_size = map_size
        self._windows = {map_size: centred_hann(map_size)}
        self._clip_margin = clip_margin

    def _narrow_to(self, region: float) -> None:
        """Offer searches over ``region`` (< 1) of the usual one at the usual resolution:
        a crop of ``region·256`` pixels, whose maps have ``region·S`` cells a side (both
        whole: the networks' stride divides them); the subclass's :meth:`_infer` must
        take that input."""
        cells, pixels = self._map_size * region, self.SEARCH_SIZE * region
        if not (0.0 < region < 1.0 and cells == int(cells) and pixels == int(pixels)):
            raise ValueError(f"{self.name}: a narrow region of {region} is not a whole number of cells")
        self.narrow_region = region
        self._windows[int(cells)] = centred_hann(int(cells))

    def _template_crop(self, frame: Frame, box: Box) -> np.ndarray:
        """The normalised template crop: a ``2·sqrt(w·h)`` square around ``box``, resized to 128."""
        side = ostrack_side(box.w, box.h, self.TEMPLATE_FACTOR)
        return normalise(ostrack_crop(frame, box.center, side, self.TEMPLATE_SIZE))

    def _search_crop(
        self, frame: Frame, center: tuple[float, float], size: tuple[float, float], search_scale: float
    ) -> tuple[np.ndarray, int]:
        """A ``4·sqrt(w·h)·search_scale`` square around ``center``, resized to 256 — or,
        at :attr:`narrow_region`, to that share of 256, the usual resolution."""
        side = ostrack_side(size[0], size[1], self.SEARCH_FACTOR * search_scale)
        pixels = self.SEARCH_SIZE
        if search_scale < 1.0:
            if search_scale != self.narrow_region:
                raise ValueError(f"{self.name}: no search narrower than usual but at {self.narrow_region}")
            pixels = round(self.SEARCH_SIZE * search_scale)
        return normalise(ostrack_crop(frame, center, side, pixels)), side

    def _decode(self, maps: Sequence[np.ndarray], geometry: int, frame: Frame,
                center: tuple[float, float], size: tuple[float, float], elapsed: int) -> Found:
        """The head's box, clipped to the frame. ``score`` is the raw score at the chosen
        cell, ``penalized`` the windowed score that chose it, ``peak`` the map's raw
        maximum (upstream's confidence); ``elapsed`` changes nothing, the size not being
        smoothed."""
        score_map, size_map, offset_map = maps
        cells = score_map.shape[-1]
        # The size head was trained on the usual region: its sizes are fractions of that
        # region's side also where the crop is narrower (and its map smaller).
        head = decode(score_map[0, 0], size_map[0], offset_map[0], self._windows[cells], center, geometry,
                      size_side=geometry * self._map_size / cells)
        return Found(
            box=clip_box(head.cx - head.w / 2, head.cy - head.h / 2, head.w, head.h, frame, self._clip_margin),
            score=head.score,
            penalized=head.windowed,
            peak=head.peak,
            evidence=logit(head.score),
        )
