"""LightFC (Li et al., "Lightweight Full-Convolutional Siamese Tracker", 2023) on
onnxruntime: the most accurate RD hclt has, and four to five times the cost of NanoTrack.

A MobileNetV2 backbone embeds the template once and every search crop; a pixel-wise
correlation fusion and three centre heads (score, size, offset) give the 16×16 maps that
OSTrack's post-processing reads (:mod:`hclt_cli.detectors.center_head`): RGB crops with
ImageNet mean/std, factor 2 → 128 for the template and 4 → 256 for the search, black
outside the frame, the arg-max of the score times a centred Hann window, no shape penalty
and no size smoothing, the box clipped to the frame with a 2-pixel margin (upstream
``lib/test/tracker/lightfc.py``).

Two weight sets, two graph layouts:

- ``lightfc`` (fp32): five graphs converted from the upstream ncnn files by ``hclt models
  pull`` — ``lightfc_search`` (the backbone, dynamic input size, also embedding the
  128×128 template), ``lightfc_fusion``, ``lightfc_score``, ``lightfc_size`` and
  ``lightfc_offset``;
- ``lightfc-w8a8``: the upstream int8 pair — ``backbone`` (the template) and ``tracking``
  (search backbone, fusion and heads in one graph).
"""

from __future__ import annotations

import time

import numpy as np

from hclt_cli.detectors.base import Detection, Frame, ModelFiles, register
from hclt_cli.detectors.center_head import centred_hann, clip_box, decode, normalise
from hclt_cli.detectors.confidence import ScoreScale, logit
from hclt_cli.detectors.crops import ostrack_crop, ostrack_side
from hclt_cli.geometry import Box
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.runtime.onnx import make_session

CLIP_MARGIN = 2.0
"""Upstream's ``clip_box`` margin."""
TEMPLATE_FACTOR, TEMPLATE_SIZE = 2.0, 128
SEARCH_FACTOR, SEARCH_SIZE = 4.0, 256
MAP_SIZE = 16

SCORE_SCALES = {
    "lightfc": ScoreScale(center=-0.104, width=0.298),
    "lightfc-w8a8": ScoreScale(center=-0.093, width=0.362),
}
"""Confidence from the logit of the raw score at the chosen cell, per weight set
(:mod:`hclt_cli.detectors.confidence`)."""


class LightFC:
    """A LightFC RD over either graph layout (``_embed``/``_maps`` differ)."""

    def __init__(self, name: str, files: ModelFiles, runtime: RuntimeConfig) -> None:
        self.name = name
        self.score_scale = SCORE_SCALES[name]
        self._fp32 = "lightfc_search" in files
        if self._fp32:
            self._backbone = make_session(files["lightfc_search"], runtime)
            self._fusion = make_session(files["lightfc_fusion"], runtime)
            self._heads = [make_session(files[f"lightfc_{role}"], runtime) for role in ("score", "size", "offset")]
        else:
            self._backbone = make_session(files["backbone"], runtime)
            self._tracking = make_session(files["tracking"], runtime)
        self._window = centred_hann(MAP_SIZE)
        self._template: np.ndarray | None = None

    def init(self, frame: Frame, box: Box) -> None:
        """Embed the template: a ``2·sqrt(w·h)`` square around ``box``, resized to 128."""
        side = ostrack_side(box.w, box.h, TEMPLATE_FACTOR)
        crop = normalise(ostrack_crop(frame, box.center, side, TEMPLATE_SIZE))
        self._template = self._backbone.run(None, {self._backbone.get_inputs()[0].name: crop})[0]

    def update(self, frame: Frame, box: Box) -> None:
        """No-op: upstream takes the template once, from the first frame."""

    def detect(
        self,
        frame: Frame,
        center: tuple[float, float],
        size: tuple[float, float],
        *,
        search_scale: float = 1.0,
        elapsed: int = 1,
    ) -> Detection:
        """Search a ``4·sqrt(w·h)·search_scale`` square around ``center``; ``score`` is the
        raw score at the chosen cell, ``extras["peak"]`` the map's raw maximum (upstream's
        confidence). ``elapsed`` changes nothing: the size is not smoothed."""
        assert self._template is not None, "init() first"
        t0 = time.perf_counter()
        side = ostrack_side(size[0], size[1], SEARCH_FACTOR * search_scale)
        search = normalise(ostrack_crop(frame, center, side, SEARCH_SIZE))

        t1 = time.perf_counter()
        score_map, size_map, offset_map = self._maps(search)
        infer_s = time.perf_counter() - t1

        head = decode(score_map[0, 0], size_map[0], offset_map[0], self._window, center, side)
        evidence = logit(head.score)
        return Detection(
            box=clip_box(head.cx - head.w / 2, head.cy - head.h / 2, head.w, head.h, frame, CLIP_MARGIN),
            score=head.score,
            confidence=self.score_scale(evidence),
            penalized_score=head.windowed,
            time_s=time.perf_counter() - t0,
            extras={"peak": head.peak, "evidence": evidence, "crop_s": t1 - t0, "infer_s": infer_s},
        )

    def _maps(self, search: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Score, size and offset maps of one normalised search crop."""
        if not self._fp32:
            score, size, offset = self._tracking.run(
                ["score_map", "size_map", "offset_map"], {"template_features": self._template, "search": search})
            return score, size, offset
        features = self._backbone.run(None, {"image": search})[0]
        fused = self._fusion.run(None, {"template_features": self._template, "search_features": features})[0]
        score, size, offset = (head.run(None, {"fused": fused})[0] for head in self._heads)
        return score, size, offset


@register("lightfc", kind="rd", model="lightfc_fp32",
          summary="LightFC (MobileNetV2), fp32 graphs converted from the upstream ncnn files")
def lightfc(files: ModelFiles, runtime: RuntimeConfig) -> LightFC:
    return LightFC("lightfc", files, runtime)


@register("lightfc-w8a8", kind="rd", model="lightfc_w8a8", summary="LightFC, the upstream int8 (W8A8) ONNX pair")
def lightfc_w8a8(files: ModelFiles, runtime: RuntimeConfig) -> LightFC:
    return LightFC("lightfc-w8a8", files, runtime)
