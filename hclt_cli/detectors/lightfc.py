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

The fp32 graphs also search a narrower region at the same resolution
(:data:`NARROW_REGION`): the backbone takes any input size, the heads are convolutions
that take any map, and the fusion's reshapes are set for the smaller map while loading
(:func:`~hclt_cli.runtime.onnx.load_with_map_side`). A 192-pixel crop, three target
sizes wide instead of four, costs about 0.6 of a usual call, and finds a target whose
place is already known about as well: the closed loop can check the FD's doubts with it
(``switching.narrow_checks``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hclt_cli.detectors.base import Frame, ModelFiles, register
from hclt_cli.detectors.center_head import CentreHeadRD
from hclt_cli.detectors.confidence import ScoreScale
from hclt_cli.geometry import Box
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.runtime.onnx import load_with_dynamic_input, load_with_map_side, make_session

CLIP_MARGIN = 2.0
"""Upstream's ``clip_box`` margin."""
MAP_SIZE = 16
NARROW_REGION = 0.75
"""The narrower search of the fp32 graphs: 0.75 of the usual region, a 192-pixel crop
and 12×12 maps."""

SCORE_SCALES = {
    "lightfc": ScoreScale(center=-0.104, width=0.298),
    "lightfc-w8a8": ScoreScale(center=-0.093, width=0.362),
}
"""Confidence from the logit of the raw score at the chosen cell, per weight set
(:mod:`hclt_cli.detectors.confidence`)."""


class LightFC(CentreHeadRD):
    """A LightFC RD over either graph layout (``init``'s backbone is shared, ``_infer``
    differs)."""

    def __init__(self, name: str, files: ModelFiles, runtime: RuntimeConfig) -> None:
        super().__init__(name, SCORE_SCALES[name], map_size=MAP_SIZE, clip_margin=CLIP_MARGIN)
        self._fp32 = "lightfc_search" in files
        if self._fp32:
            self._backbone = make_session(files["lightfc_search"], runtime)
            self._fusion = make_session(files["lightfc_fusion"], runtime)
            self._heads = [make_session(files[f"lightfc_{role}"], runtime) for role in ("score", "size", "offset")]
            cells = round(MAP_SIZE * NARROW_REGION)
            self._narrow_fusion = make_session(
                load_with_map_side(files["lightfc_fusion"], "search_features", cells), runtime,
                label=str(files["lightfc_fusion"]))
            self._narrow_heads = [
                make_session(load_with_dynamic_input(files[f"lightfc_{role}"], "fused"), runtime,
                             label=str(files[f"lightfc_{role}"]))
                for role in ("score", "size", "offset")]
            self._narrow_to(NARROW_REGION)
        else:
            self._backbone = make_session(files["backbone"], runtime)
            self._tracking = make_session(files["tracking"], runtime)

    def init(self, frame: Frame, box: Box) -> None:
        """Embed the template crop with the backbone."""
        crop = self._template_crop(frame, box)
        self._template = self._backbone.run(None, {self._backbone.get_inputs()[0].name: crop})[0]

    def _infer(self, template: np.ndarray, search: np.ndarray) -> Sequence[np.ndarray]:
        if not self._fp32:
            return self._tracking.run(
                ["score_map", "size_map", "offset_map"], {"template_features": template, "search": search})
        features = self._backbone.run(None, {"image": search})[0]
        narrow = features.shape[-1] != MAP_SIZE
        fusion, heads = (self._narrow_fusion, self._narrow_heads) if narrow else (self._fusion, self._heads)
        fused = fusion.run(None, {"template_features": template, "search_features": features})[0]
        return [head.run(None, {"fused": fused})[0] for head in heads]


@register("lightfc", kind="rd", model="lightfc_fp32",
          summary="LightFC (MobileNetV2), fp32 graphs converted from the upstream ncnn files")
def lightfc(files: ModelFiles, runtime: RuntimeConfig) -> LightFC:
    return LightFC("lightfc", files, runtime)


@register("lightfc-w8a8", kind="rd", model="lightfc_w8a8", summary="LightFC, the upstream int8 (W8A8) ONNX pair")
def lightfc_w8a8(files: ModelFiles, runtime: RuntimeConfig) -> LightFC:
    return LightFC("lightfc-w8a8", files, runtime)
