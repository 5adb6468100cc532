"""LightTrack-Mobile (researchmm/LightTrack, CVPR'21) on onnxruntime, from the OpenVINO
IR of the official weights converted to ONNX.

Its post-processing is Ocean's, the same penalties and cosine window as NanoTrack, so
it reuses :mod:`~hclt_cli.detectors.ocean`. What differs:

- crops of 128 (template) and 256 (search), the search side ``2·s_z``; upstream
  switches to a 288 search for tiny targets, which these fixed-shape graphs cannot, so
  the search is always 256;
- the graphs take the BGR ``uint8`` crop as NHWC and do the RGB swap and ImageNet
  normalisation themselves, and the head already applies the sigmoid;
- the size is blended *twice* per frame, as upstream writes it (see :meth:`LightTrack._decode`);
- upstream feeds its continuous centre (``x + w/2``, hclt's convention) straight into
  the pysot crop, whose pixel-index convention would want ``x + (w − 1)/2``. That
  half-pixel slip is reproduced, not corrected: it is what the weights were tuned with.

Hyper-parameters are the config defaults (penalty_k 0.062, window influence 0.38,
lr 0.765), with which the reference benchmark numbers were measured.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hclt_cli.detectors.base import Frame, ModelFiles, register
from hclt_cli.detectors.confidence import ScoreScale, logit
from hclt_cli.detectors.crops import context_side, mean_colour, siamfc_crop
from hclt_cli.detectors.ocean import PenaltyParams, clip_state, decode_ltrb, hanning_window, ocean_step
from hclt_cli.detectors.siamese import Found, SiameseRD
from hclt_cli.geometry import Box
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.runtime.onnx import make_session

LIGHTTRACK_M = PenaltyParams(window_influence=0.38, penalty_k=0.062, lr=0.765)


SCORE_SCALE = ScoreScale(center=6.159, width=1.060)
"""Confidence from the logit of the raw peak (the graph applies the sigmoid)."""


class LightTrack(SiameseRD[float]):
    """The LightTrack-M RD; ``detect`` is upstream ``track()`` with its state passed in."""

    EXEMPLAR = 128
    INSTANCE = 256

    def __init__(
        self, name: str, files: ModelFiles, runtime: RuntimeConfig, params: PenaltyParams
    ) -> None:
        super().__init__(name, SCORE_SCALE)
        self.params = params
        self._z_net = make_session(files["z_feature"], runtime)
        self._x_net = make_session(files["x_feature"], runtime)
        self._head = make_session(files["head"], runtime)
        self._window = hanning_window(int(self._head.get_outputs()[0].shape[-1]))
        self._fill = (0, 0, 0)

    def init(self, frame: Frame, box: Box) -> None:
        """Embed the template (side ``round(s_z)`` → 128), padded with this frame's mean
        colour, which also pads every later search crop."""
        self._fill = mean_colour(frame)
        side = round(context_side(box.w, box.h))
        crop = siamfc_crop(frame, box.center, side, self.EXEMPLAR, self._fill)
        self._template = self._z_net.run(["zf"], {"z": crop[None]})[0]

    def _search_crop(
        self, frame: Frame, center: tuple[float, float], size: tuple[float, float], search_scale: float
    ) -> tuple[np.ndarray, float]:
        """A square of side ``2·s_z·search_scale`` around ``center``, resized to 256; the
        geometry is the scale from frame to crop pixels."""
        s_z = context_side(*size)
        scale_z = self.EXEMPLAR / s_z
        s_x = (s_z + (self.INSTANCE - self.EXEMPLAR) / scale_z) * search_scale
        return siamfc_crop(frame, center, round(s_x), self.INSTANCE, self._fill), scale_z / search_scale

    def _infer(self, template: np.ndarray, search: np.ndarray) -> Sequence[np.ndarray]:
        features = self._x_net.run(["xf"], {"x": search[None]})[0]
        return self._head.run(["cls", "reg"], {"zf": template, "xf": features})

    def _decode(self, maps: Sequence[np.ndarray], geometry: float, frame: Frame,
                center: tuple[float, float], size: tuple[float, float], elapsed: int) -> Found:
        """The penalised peak's box, its size blended in twice as Ocean does."""
        score_map, ltrb = maps
        score = score_map.ravel()
        step = ocean_step(score, decode_ltrb(ltrb), size, geometry, self._window, self.params, elapsed)
        dx, dy, pred_w, pred_h = step.shift
        (w, h), lr = size, step.lr
        # Ocean blends twice: res = pred·lr + old·(1 − lr), then new = old·(1 − lr) + res·lr.
        res_w, res_h = pred_w * lr + w * (1 - lr), pred_h * lr + h * (1 - lr)
        cx, cy, new_w, new_h = clip_state(
            center[0] + dx,
            center[1] + dy,
            w * (1 - lr) + res_w * lr,
            h * (1 - lr) + res_h * lr,
            frame,
        )
        return Found(
            box=Box.from_center(cx, cy, new_w, new_h),
            score=step.peak.score,
            penalized=step.peak.pscore,
            peak=float(score.max()),
            evidence=logit(step.peak.score),
        )


@register(
    "lighttrack-m",
    kind="rd",
    model="lighttrack_m",
    summary="LightTrack-Mobile (CVPR'21, converted from OpenVINO)",
)
def lighttrack_m(files: ModelFiles, runtime: RuntimeConfig) -> LightTrack:
    return LightTrack("lighttrack-m", files, runtime, LIGHTTRACK_M)
