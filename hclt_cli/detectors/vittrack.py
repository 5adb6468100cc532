"""ViTTrack (OpenCV zoo ``vitTracker.onnx``, Sept 2023) on onnxruntime.

An OSTrack-style one-stream transformer: template and search crop go through one graph
on every call, and a centre head gives a score map, the box size and a sub-cell offset
Post-processing is OSTrack's: a centred Hann window *multiplies* the
score map, the arg-max cell gives the box, no shape penalty and no size smoothing.

Choices:

- **RGB** input with ImageNet mean/std, as the OSTrack harness feeds it (OpenCV's
  TrackerVit feeds BGR; RGB measured better on the benchmark sequences).
- **No lost gate.** OpenCV freezes its state when the windowed score is below 0.2;
  that cost 0.08 AUC on the benchmark. Losing the target is the closed loop's decision,
  which gets the score instead.
- Boxes are OSTrack's ``(x, y, w, h)`` with centre ``x + w/2``, which is hclt's
  convention: no conversion.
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

SCORE_SCALE = ScoreScale(center=-0.164, width=0.299)
"""Confidence from the logit of the raw peak (:mod:`hclt_cli.detectors.confidence`)."""
CLIP_MARGIN = 10.0
"""OSTrack's ``clip_box`` margin: at least this much of the box stays inside the frame
and no side drops below it."""


class ViTTrack:
    """The ViTTrack RD. ``detect`` is OSTrack's ``track()`` with the previous box given
    as ``center`` and ``size``."""

    TEMPLATE_FACTOR = 2.0
    SEARCH_FACTOR = 4.0
    TEMPLATE_SIZE = 128
    SEARCH_SIZE = 256

    def __init__(self, name: str, files: ModelFiles, runtime: RuntimeConfig) -> None:
        self.name = name
        self._net = make_session(files["vitTracker"], runtime)
        self._window = centred_hann(int(self._net.get_outputs()[0].shape[-1]))
        self._template: np.ndarray | None = None

    def init(self, frame: Frame, box: Box) -> None:
        """Take the template: a ``2·sqrt(w·h)`` square around ``box``, resized to 128."""
        side = ostrack_side(box.w, box.h, self.TEMPLATE_FACTOR)
        self._template = normalise(ostrack_crop(frame, box.center, side, self.TEMPLATE_SIZE))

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
        """Search a ``4·sqrt(w·h)·search_scale`` square around ``center``.

        ``score`` is the raw sigmoid score at the chosen cell, ``penalized_score`` the
        windowed score that chose it (what OpenCV calls the tracking score), and
        ``extras["peak"]`` the raw maximum of the map. ``elapsed`` changes nothing: the
        box size is not smoothed.
        """
        assert self._template is not None, "init() first"
        t0 = time.perf_counter()
        side = ostrack_side(size[0], size[1], self.SEARCH_FACTOR * search_scale)
        search = normalise(ostrack_crop(frame, center, side, self.SEARCH_SIZE))

        t1 = time.perf_counter()
        score_map, size_map, offset_map = self._net.run(
            ["output1", "output2", "output3"], {"template": self._template, "search": search}
        )
        infer_s = time.perf_counter() - t1

        head = decode(score_map[0, 0], size_map[0], offset_map[0], self._window, center, side)
        evidence = logit(head.score)
        return Detection(
            box=clip_box(head.cx - head.w / 2, head.cy - head.h / 2, head.w, head.h, frame, CLIP_MARGIN),
            score=head.score,
            confidence=SCORE_SCALE(evidence),
            penalized_score=head.windowed,
            time_s=time.perf_counter() - t0,
            extras={"peak": head.peak, "evidence": evidence, "crop_s": t1 - t0, "infer_s": infer_s},
        )


@register("vittrack", kind="rd", model="vittrack_2023", summary="ViTTrack (OpenCV zoo, Sept 2023)")
def vittrack(files: ModelFiles, runtime: RuntimeConfig) -> ViTTrack:
    return ViTTrack("vittrack", files, runtime)
