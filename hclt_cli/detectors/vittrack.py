"""ViTTrack (OpenCV zoo ``vitTracker.onnx``, Sept 2023) on onnxruntime.

An OSTrack-style one-stream transformer: template and search crop go through one graph
on every call, and a centre head gives a score map, the box size and a sub-cell offset.
Post-processing is OSTrack's: a centred Hann window *multiplies* the score map, the
arg-max cell gives the box, no shape penalty and no size smoothing.

Choices:

- **RGB** input with ImageNet mean/std, as the OSTrack harness it was trained in feeds
  it (OpenCV's TrackerVit feeds BGR, which scored worse).
- **No lost gate.** OpenCV freezes its state when the windowed score is below 0.2,
  which scored worse too. Losing the target is the closed loop's decision, which gets
  the score instead.
- Boxes are OSTrack's ``(x, y, w, h)`` with centre ``x + w/2``, which is hclt's
  convention: no conversion.

``docs/design-choices.md`` (Porting the detectors) has what each choice was worth.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hclt_cli.detectors.base import Frame, ModelFiles, register
from hclt_cli.detectors.center_head import CentreHeadRD
from hclt_cli.detectors.confidence import ScoreScale
from hclt_cli.geometry import Box
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.runtime.onnx import make_session

SCORE_SCALE = ScoreScale(center=-0.164, width=0.299)
"""Confidence from the logit of the raw peak (:mod:`hclt_cli.detectors.confidence`)."""
CLIP_MARGIN = 10.0
"""OSTrack's ``clip_box`` margin: at least this much of the box stays inside the frame
and no side drops below it."""


class ViTTrack(CentreHeadRD):
    """The ViTTrack RD. ``detect`` is OSTrack's ``track()`` with the previous box given
    as ``center`` and ``size``; its ``penalized_score`` is what OpenCV calls the tracking
    score."""

    def __init__(self, name: str, files: ModelFiles, runtime: RuntimeConfig) -> None:
        self._net = make_session(files["vitTracker"], runtime)
        map_size = int(self._net.get_outputs()[0].shape[-1])
        super().__init__(name, SCORE_SCALE, map_size=map_size, clip_margin=CLIP_MARGIN)

    def init(self, frame: Frame, box: Box) -> None:
        """Take the template: the normalised crop itself, which the one graph embeds on
        every call."""
        self._template = self._template_crop(frame, box)

    def _infer(self, template: np.ndarray, search: np.ndarray) -> Sequence[np.ndarray]:
        return self._net.run(["output1", "output2", "output3"], {"template": template, "search": search})


@register("vittrack", kind="rd", model="vittrack_2023", summary="ViTTrack (OpenCV zoo, Sept 2023)")
def vittrack(files: ModelFiles, runtime: RuntimeConfig) -> ViTTrack:
    return ViTTrack("vittrack", files, runtime)
