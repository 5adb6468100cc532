"""NanoTrack v1 / v2 / v3 (HonglinChu/SiamTrackers) on onnxruntime or the RK3588 NPU,
with the Ocean-style point-head post-processing of :mod:`~hclt_cli.detectors.ocean`.

One class serves the three versions: they differ only in their weights, the
hyper-parameters of ``configv{1,2,3}.yaml`` (:class:`PenaltyParams`) and the score-map
size, which is read from the head's output shape (16 for v1/v2, 15 for v3) rather than
configured, so a re-exported head cannot disagree with its grid.

Files: the upstream ``backbone.onnx``, whose input is fixed at 255×255, and
``head.onnx``. The detector asks :func:`~hclt_cli.runtime.backends.open_sessions` for three
roles (:func:`model_parts`): template backbone, search backbone, head. On onnxruntime the
two backbone roles are one session whose input is made dynamic at load time, so it
embeds both the 127×127 template and the 255×255 search crop; on the NPU they are two
fixed-size ``.rknn`` builds (``backbone_127``, ``backbone_255``) on cores of their own.
The derived ``backbone_dyn.onnx`` of the shared model folder is not used: users
download only the upstream files.

Channel order: **BGR**, as the frames arrive. The upstream PyTorch tracker and its
training read images with ``cv2.imread``, so the network learnt BGR; OpenCV's
TrackerNano feeds RGB. Neither order won consistently across v1–v3 on the benchmark
sequences, too small a difference to justify departing from training.

Coordinates: upstream starts from the pysot centre ``x + (w − 1)/2`` and keeps its
state in that convention; hclt centres are ``x + w/2``. :meth:`NanoTrack.detect`
converts on entry (−0.5) and on exit (+0.5), so running it on its own previous box
walks exactly the upstream state sequence. Upstream itself reports ``cx − w/2`` without
the half pixel, so its output boxes sit 0.5 px up-left of ours, which moves the scores
very little (``docs/design-choices.md``, Porting the detectors).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hclt_cli.detectors.base import Frame, ModelFiles, register
from hclt_cli.detectors.confidence import ScoreScale
from hclt_cli.detectors.crops import context_side, mean_colour, siamfc_crop
from hclt_cli.detectors.ocean import PenaltyParams, clip_state, decode_ltrb, hanning_window, ocean_step, sigmoid
from hclt_cli.detectors.siamese import Found, SiameseRD
from hclt_cli.errors import ModelError
from hclt_cli.geometry import Box
from hclt_cli.runtime.backends import ImageInput, ModelPart, open_sessions
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.runtime.session import Session

NANOTRACK_V1 = PenaltyParams(window_influence=0.462, penalty_k=0.148, lr=0.390)
NANOTRACK_V2 = PenaltyParams(window_influence=0.490, penalty_k=0.150, lr=0.385)
NANOTRACK_V3 = PenaltyParams(window_influence=0.455, penalty_k=0.138, lr=0.348)

SCORE_SCALES = {
    "nanotrack-v1": ScoreScale(center=3.632, width=1.629),
    "nanotrack-v2": ScoreScale(center=4.413, width=1.300),
    "nanotrack-v3": ScoreScale(center=4.908, width=1.702),
}
"""Confidence from the foreground-minus-background logit at the chosen cell, per
version (:mod:`hclt_cli.detectors.confidence`). The logit is read from the head's output
directly: the softmax score rounds to 1.0 on most frames in float32, the logit does not."""


class NanoTrack(SiameseRD[float]):
    """A NanoTrack RD: template embedded once at :meth:`init`, search by :meth:`detect`.

    ``detect(frame, center, size)`` is upstream's ``track()`` with its state
    (``center_pos``, ``size``) passed in instead of kept: the search square, the shape
    penalties, the cosine window and the size smoothing all refer to the given
    ``center`` and ``size``, so the closed loop may point it anywhere.
    """

    EXEMPLAR = 127
    INSTANCE = 255

    def __init__(
        self, name: str, files: ModelFiles, runtime: RuntimeConfig, params: PenaltyParams
    ) -> None:
        super().__init__(name, SCORE_SCALES[name])
        self.params = params
        sessions = open_sessions(model_parts(files), runtime)
        self._template_net = sessions["template"]
        self._search_net = sessions["search"]
        self._head = sessions["head"]
        score_size = self._head.outputs[0].shape[-1]
        if not isinstance(score_size, int):
            raise ModelError(f"{name}: the head's score map has no fixed size ({score_size!r})")
        self.score_size = score_size
        self._window = hanning_window(self.score_size)
        self._fill = (0, 0, 0)

    def init(self, frame: Frame, box: Box) -> None:
        """Embed the template: a square of side ``round(s_z)`` around ``box``, padded with
        this frame's mean colour, which also pads every later search crop."""
        self._fill = mean_colour(frame)
        side = round(context_side(box.w, box.h))
        crop = siamfc_crop(frame, (box.cx - 0.5, box.cy - 0.5), side, self.EXEMPLAR, self._fill)
        self._template = self._embed(self._template_net, crop)

    def _search_crop(
        self, frame: Frame, center: tuple[float, float], size: tuple[float, float], search_scale: float
    ) -> tuple[np.ndarray, float]:
        """A square of side ``s_x = s_z·255/127·search_scale`` around ``center``; the
        geometry is the scale from frame to crop pixels.

        ``search_scale > 1`` widens the search (for the recovery search): the larger
        square is still resized to 255, so the target appears ``search_scale`` times
        smaller than in the template, and predictions are mapped back with the same
        factor. The networks were trained at one scale: up to 1.5 they still localise
        well, beyond it the boxes come out loose and then lose the target
        (``docs/design-choices.md``, Porting the detectors).
        """
        s_z = context_side(*size)
        s_x = s_z * (self.INSTANCE / self.EXEMPLAR) * search_scale
        crop = siamfc_crop(frame, _pysot(center), round(s_x), self.INSTANCE, self._fill)
        return crop, self.EXEMPLAR / s_z / search_scale

    def _infer(self, template: np.ndarray, search: np.ndarray) -> Sequence[np.ndarray]:
        features = self._embed(self._search_net, search)
        return self._head.run({"input1": template, "input2": features})

    def _decode(self, maps: Sequence[np.ndarray], geometry: float, frame: Frame,
                center: tuple[float, float], size: tuple[float, float], elapsed: int) -> Found:
        """The penalised peak's box, its size blended in once; the confidence's evidence is
        the foreground-minus-background logit there."""
        logits, ltrb = maps
        score = sigmoid(logits[0, 1] - logits[0, 0]).ravel()  # softmax over 2, foreground = 1
        step = ocean_step(score, decode_ltrb(ltrb[0]), size, geometry, self._window, self.params, elapsed)
        dx, dy, pred_w, pred_h = step.shift
        (w, h), (cx0, cy0), lr = size, _pysot(center), step.lr
        cx, cy, new_w, new_h = clip_state(
            cx0 + dx, cy0 + dy, w * (1 - lr) + pred_w * lr, h * (1 - lr) + pred_h * lr, frame
        )
        index = step.peak.index
        return Found(
            box=Box.from_center(cx + 0.5, cy + 0.5, new_w, new_h),
            score=step.peak.score,
            penalized=step.peak.pscore,
            peak=float(score.max()),
            evidence=float(logits[0, 1].flat[index]) - float(logits[0, 0].flat[index]),
        )

    @staticmethod
    def _embed(net: Session, crop: np.ndarray) -> np.ndarray:
        """Backbone features of a BGR crop."""
        return net.run({"input": crop_blob(crop)})[0]


def _pysot(center: tuple[float, float]) -> tuple[float, float]:
    """An hclt centre (``x + w/2``) in pysot's convention (``x + (w − 1)/2``)."""
    return center[0] - 0.5, center[1] - 0.5


def crop_blob(crop: np.ndarray) -> np.ndarray:
    """A BGR ``uint8`` crop as the backbone's input: raw 0–255 float32 NCHW, no mean/std
    (the upstream networks were trained on unnormalised pixels)."""
    return crop.transpose(2, 0, 1)[np.newaxis].astype(np.float32)


def model_parts(files: ModelFiles) -> tuple[ModelPart, ...]:
    """NanoTrack's networks by role, for :func:`open_sessions` and ``hclt models
    export-rknn``: both backbone roles come from the one upstream ``backbone.onnx``."""
    backbone, head = files["backbone"], files["head"]
    return (
        ModelPart("template", backbone, "backbone_127", ImageInput("input", NanoTrack.EXEMPLAR)),
        ModelPart("search", backbone, "backbone_255", ImageInput("input", NanoTrack.INSTANCE)),
        ModelPart("head", head, "head"),
    )


@register("nanotrack-v1", kind="rd", model="nanotrack_v1", summary="NanoTrack v1 (MobileNetV3)")
def nanotrack_v1(files: ModelFiles, runtime: RuntimeConfig) -> NanoTrack:
    return NanoTrack("nanotrack-v1", files, runtime, NANOTRACK_V1)


@register("nanotrack-v2", kind="rd", model="nanotrack_v2", summary="NanoTrack v2")
def nanotrack_v2(files: ModelFiles, runtime: RuntimeConfig) -> NanoTrack:
    return NanoTrack("nanotrack-v2", files, runtime, NANOTRACK_V2)


@register("nanotrack-v3", kind="rd", model="nanotrack_v3", summary="NanoTrack v3 (15×15 head)")
def nanotrack_v3(files: ModelFiles, runtime: RuntimeConfig) -> NanoTrack:
    return NanoTrack("nanotrack-v3", files, runtime, NANOTRACK_V3)
