"""LightTrack-Mobile (researchmm/LightTrack, CVPR'21) on onnxruntime, from the OpenVINO
IR of the official weights converted to ONNX.

Its post-processing is Ocean's, the same penalties and cosine window as NanoTrack, so
it reuses :func:`~hclt_cli.detectors.nanotrack.penalized_peak`. What differs:

- crops of 128 (template) and 256 (search), the search side ``2·s_z``; upstream
  switches to a 288 search for tiny targets, which these fixed-shape graphs cannot, so
  the search is always 256;
- the graphs take the BGR ``uint8`` crop as NHWC and do the RGB swap and ImageNet
  normalisation themselves, and the head already applies the sigmoid;
- the size is blended *twice* per frame, as upstream writes it (see :meth:`detect`);
- upstream feeds its continuous centre (``x + w/2``, hclt's convention) straight into
  the pysot crop, whose pixel-index convention would want ``x + (w − 1)/2``. That
  half-pixel slip is reproduced, not corrected: it is what the weights were tuned with.

Hyper-parameters are the config defaults (penalty_k 0.062, window influence 0.38,
lr 0.765), with which the reference benchmark numbers were measured.
"""

from __future__ import annotations

import time

import numpy as np

from hclt_cli.detectors.base import Detection, Frame, ModelFiles, register
from hclt_cli.detectors.confidence import ScoreScale, logit
from hclt_cli.detectors.crops import context_side, mean_colour, siamfc_crop
from hclt_cli.detectors.nanotrack import (
    PenaltyParams,
    clip_state,
    decode_ltrb,
    hanning_window,
    penalized_peak,
)
from hclt_cli.geometry import Box
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.runtime.onnx import make_session

LIGHTTRACK_M = PenaltyParams(window_influence=0.38, penalty_k=0.062, lr=0.765)


SCORE_SCALE = ScoreScale(center=6.159, width=1.060)
"""Confidence from the logit of the raw peak (the graph applies the sigmoid)."""


class LightTrack:
    """The LightTrack-M RD; ``detect`` is upstream ``track()`` with its state passed in."""

    EXEMPLAR = 128
    INSTANCE = 256

    def __init__(
        self, name: str, files: ModelFiles, runtime: RuntimeConfig, params: PenaltyParams
    ) -> None:
        self.name = name
        self.params = params
        self._z_net = make_session(files["z_feature"], runtime)
        self._x_net = make_session(files["x_feature"], runtime)
        self._head = make_session(files["head"], runtime)
        self._window = hanning_window(int(self._head.get_outputs()[0].shape[-1]))
        self._template: np.ndarray | None = None
        self._fill = (0, 0, 0)

    def init(self, frame: Frame, box: Box) -> None:
        """Embed the template (side ``round(s_z)`` → 128), padded with this frame's mean
        colour, which also pads every later search crop."""
        self._fill = mean_colour(frame)
        side = round(context_side(box.w, box.h))
        crop = siamfc_crop(frame, box.center, side, self.EXEMPLAR, self._fill)
        self._template = self._z_net.run(["zf"], {"z": crop[None]})[0]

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
        """Search a square of side ``2·s_z·search_scale`` around ``center``."""
        assert self._template is not None, "init() first"
        t0 = time.perf_counter()
        w, h = size
        s_z = context_side(w, h)
        scale_z = self.EXEMPLAR / s_z
        s_x = (s_z + (self.INSTANCE - self.EXEMPLAR) / scale_z) * search_scale
        scale = scale_z / search_scale
        crop = siamfc_crop(frame, center, round(s_x), self.INSTANCE, self._fill)

        t1 = time.perf_counter()
        features = self._x_net.run(["xf"], {"x": crop[None]})[0]
        score_map, ltrb = self._head.run(["cls", "reg"], {"zf": self._template, "xf": features})
        infer_s = time.perf_counter() - t1

        score = score_map.ravel()
        boxes = decode_ltrb(ltrb)
        peak = penalized_peak(score, boxes, (w * scale, h * scale), self._window, self.params)
        dx, dy, pred_w, pred_h = boxes[:, peak.index] / scale
        lr = 1.0 - (1.0 - peak.penalty * peak.score * self.params.lr) ** elapsed
        # Ocean blends twice: res = pred·lr + old·(1 − lr), then new = old·(1 − lr) + res·lr.
        res_w, res_h = pred_w * lr + w * (1 - lr), pred_h * lr + h * (1 - lr)
        cx, cy, new_w, new_h = clip_state(
            center[0] + dx,
            center[1] + dy,
            w * (1 - lr) + res_w * lr,
            h * (1 - lr) + res_h * lr,
            frame,
        )
        evidence = logit(peak.score)
        return Detection(
            box=Box.from_center(cx, cy, new_w, new_h),
            score=peak.score,
            confidence=SCORE_SCALE(evidence),
            penalized_score=peak.pscore,
            time_s=time.perf_counter() - t0,
            extras={"peak": float(score.max()), "evidence": evidence, "crop_s": t1 - t0, "infer_s": infer_s},
        )


@register(
    "lighttrack-m",
    kind="rd",
    model="lighttrack_m",
    summary="LightTrack-Mobile (CVPR'21, converted from OpenVINO)",
)
def lighttrack_m(files: ModelFiles, runtime: RuntimeConfig) -> LightTrack:
    return LightTrack("lighttrack-m", files, runtime, LIGHTTRACK_M)
