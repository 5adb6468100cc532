"""FEAR-XS (PinataFarms/FEARTracker, ECCV'22) on onnxruntime, from the CoreML demo
weights converted to ONNX.

What sets it apart from the other RDs: its crops are **anisotropic** (the box grown by
a fraction of its own width and height, stretched to a square), and with the repository
defaults there is no cosine window, no shape penalty and no size smoothing — the box is
simply the regression at the score arg-max. The ImageNet normalisation is inside the
converted graphs, so crops go in as RGB 0–255 float32.

Boxes are upstream's integer ``(x, y, w, h)`` with centre ``x + w/2``, hclt's convention:
the given ``center``/``size`` become that box, no half-pixel shift. As upstream, results
are rounded to whole pixels.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hclt_cli.detectors.base import Frame, ModelFiles, register
from hclt_cli.detectors.confidence import ScoreScale
from hclt_cli.detectors.crops import fear_context, fear_crop, mean_colour
from hclt_cli.detectors.ocean import STRIDE, sigmoid
from hclt_cli.detectors.siamese import Found, SiameseRD
from hclt_cli.geometry import Box
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.runtime.onnx import make_session

MIN_SIDE = 3
"""Upstream's ``clamp_bbox`` minimum side."""

Context = tuple[int, int, int, int]
"""A crop window ``(x0, y0, width, height)`` in frame pixels (:func:`fear_context`)."""


def clamp_box(x: float, y: float, w: float, h: float, frame: Frame) -> tuple[int, int, int, int]:
    """Upstream ``clamp_bbox``: the top-left clipped to the frame, the bottom-right
    clipped from the *clipped* top-left plus the size, truncated to integers, then any
    side below ``MIN_SIDE`` widened back and shifted left/up to stay inside."""
    frame_h, frame_w = frame.shape[:2]
    x1, y1 = min(max(0, x), frame_w), min(max(0, y), frame_h)
    x2, y2 = min(max(0, x1 + w), frame_w), min(max(0, y1 + h), frame_h)
    x1, y1, w, h = int(x1), int(y1), int(x2 - x1), int(y2 - y1)
    if w < MIN_SIDE:
        w = MIN_SIDE
        x1 -= max(0, x1 + w - frame_w)
    if h < MIN_SIDE:
        h = MIN_SIDE
        y1 -= max(0, y1 + h - frame_h)
    return x1, y1, w, h


SCORE_SCALE = ScoreScale(center=2.055, width=1.834)
"""Confidence from the classification logit at the arg-max (the graph outputs logits;
their sigmoid rounds to 1.0 on most frames in float32)."""


class FEAR(SiameseRD[Context]):
    """The FEAR-XS RD. ``detect`` is upstream ``FEARTracker.update()`` with the previous
    box passed in as ``center`` and ``size``; its arg-max is taken on the raw map, so
    ``penalized_score`` equals ``score``. The released weights have no dynamic template
    update ("NoEmbs"), so the template is the first frame's."""

    TEMPLATE_OFFSET = 0.2
    SEARCH_OFFSET = 2.0
    TEMPLATE_SIZE = 128
    SEARCH_SIZE = 256

    def __init__(self, name: str, files: ModelFiles, runtime: RuntimeConfig) -> None:
        super().__init__(name, SCORE_SCALE)
        self._init_net = make_session(files["init"], runtime)
        self._track_net = make_session(files["track"], runtime)
        self._fill = (0, 0, 0)

    def init(self, frame: Frame, box: Box) -> None:
        """Embed the template: ``box`` (clamped to the frame as upstream does) grown by
        20 % per side, stretched to 128×128; the frame's mean colour pads it and every
        later search crop."""
        self._fill = mean_colour(frame)
        clamped = clamp_box(*box.as_tuple(), frame)
        context = fear_context(clamped, self.TEMPLATE_OFFSET)
        crop = fear_crop(frame, context, self.TEMPLATE_SIZE, self._fill)
        self._template = self._init_net.run(["features"], {"image": _blob(crop)})[0]

    def _search_crop(
        self, frame: Frame, center: tuple[float, float], size: tuple[float, float], search_scale: float
    ) -> tuple[np.ndarray, Context]:
        """The box at ``center``/``size`` grown to ``5w × 5h`` (``× search_scale``),
        stretched to 256²; the geometry is that window in the frame."""
        w, h = size
        offset = ((1 + 2 * self.SEARCH_OFFSET) * search_scale - 1) / 2
        context = fear_context((center[0] - w / 2, center[1] - h / 2, w, h), offset)
        return fear_crop(frame, context, self.SEARCH_SIZE, self._fill), context

    def _infer(self, template: np.ndarray, search: np.ndarray) -> Sequence[np.ndarray]:
        return self._track_net.run(["bbox", "cls"], {"image": _blob(search), "template_features": template})

    def _decode(self, maps: Sequence[np.ndarray], geometry: Context, frame: Frame,
                center: tuple[float, float], size: tuple[float, float], elapsed: int) -> Found:
        """The regression at the score's arg-max, stretched back by the window's aspect
        and rounded to whole pixels, as upstream."""
        ltrb, logits = maps
        score = sigmoid(logits[0, 0])
        row, col = np.unravel_index(int(np.argmax(score)), score.shape)
        cells = score.shape[0]
        gx = (col - cells // 2) * STRIDE + self.SEARCH_SIZE // 2
        gy = (row - cells // 2) * STRIDE + self.SEARCH_SIZE // 2
        left, top, right, bottom = ltrb[0, :, row, col]
        sx, sy = geometry[2] / self.SEARCH_SIZE, geometry[3] / self.SEARCH_SIZE
        x = round((gx - left) * sx + geometry[0])
        y = round((gy - top) * sy + geometry[1])
        bw = max(MIN_SIDE, round((left + right) * sx))
        bh = max(MIN_SIDE, round((top + bottom) * sy))
        best = float(score[row, col])
        return Found(
            box=Box(*map(float, clamp_box(x, y, bw, bh, frame))),
            score=best,
            penalized=best,
            peak=best,
            evidence=float(logits[0, 0, row, col]),
        )


def _blob(crop: np.ndarray) -> np.ndarray:
    """BGR ``uint8`` crop → RGB float32 NCHW, raw 0–255 (the graph normalises)."""
    return crop[:, :, ::-1].transpose(2, 0, 1)[np.newaxis].astype(np.float32)


@register("fear-xs", kind="rd", model="fear_xs", summary="FEAR-XS (ECCV'22, converted from CoreML)")
def fear_xs(files: ModelFiles, runtime: RuntimeConfig) -> FEAR:
    return FEAR("fear-xs", files, runtime)
