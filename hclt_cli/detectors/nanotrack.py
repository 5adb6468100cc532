"""NanoTrack v1 / v2 / v3 (HonglinChu/SiamTrackers) on onnxruntime or the RK3588 NPU, and
the Ocean-style point-head post-processing it shares with LightTrack.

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
the half pixel, so its output boxes sit 0.5 px up-left of ours (on the 14 benchmark
sequences that shift moves the success AUC by 0.002).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from hclt_cli.detectors.base import Detection, Frame, ModelFiles, register
from hclt_cli.detectors.confidence import ScoreScale
from hclt_cli.detectors.crops import context_side, mean_colour, siamfc_crop
from hclt_cli.errors import ModelError
from hclt_cli.geometry import Box
from hclt_cli.runtime.backends import ImageInput, ModelPart, open_sessions
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.runtime.session import Session

STRIDE = 16
"""Total stride of the backbone: one score cell per 16 crop pixels."""

MIN_SIDE = 10.0
"""Smallest box side the Ocean/pysot clip allows (pysot's ``_bbox_clip``)."""


@dataclass(frozen=True)
class PenaltyParams:
    """The three knobs of the SiamFC/Ocean post-processing.

    ``window_influence``: weight of the cosine window against the penalised score;
    raising it keeps the box near the search centre and ignores distractors further out,
    at the cost of losing fast motion. ``penalty_k``: how strongly a change of scale or
    aspect ratio relative to the given size is penalised. ``lr``: how much of the
    predicted size is taken per frame (scaled by the score); lower is smoother but lags.
    """

    window_influence: float
    penalty_k: float
    lr: float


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


def sigmoid(x: np.ndarray) -> np.ndarray:
    """Logistic function written with tanh, which cannot overflow for large logits."""
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def hanning_window(size: int) -> np.ndarray:
    """SiamFC's cosine window over a ``size``² score map, flattened row-major
    (``np.hanning``: zero at the map's edges)."""
    hann = np.hanning(size)
    return np.outer(hann, hann).ravel()


def decode_ltrb(ltrb: np.ndarray) -> np.ndarray:
    """Boxes ``(cx, cy, w, h)`` per score cell, in crop pixels relative to the crop
    centre, from a ``(4, S, S)`` map of distances ``(l, t, r, b)`` to the box edges.

    Cell ``(i, j)`` sits at ``((j − S//2)·16, (i − S//2)·16)`` from the centre. Returns
    an array ``(4, S·S)`` in row-major cell order.
    """
    size = ltrb.shape[-1]
    offsets = (np.arange(size, dtype=np.float32) - size // 2) * STRIDE
    px, py = np.meshgrid(offsets, offsets)
    left, top, right, bottom = ltrb.reshape(4, -1)
    x1, y1 = px.ravel() - left, py.ravel() - top
    x2, y2 = px.ravel() + right, py.ravel() + bottom
    return np.stack([(x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1])


@dataclass(frozen=True, slots=True)
class Peak:
    """The cell chosen by :func:`penalized_peak` and the terms that chose it."""

    index: int
    score: float
    """Raw classification score at the cell."""
    penalty: float
    """Scale/aspect penalty at the cell (1 = no change of shape)."""
    pscore: float
    """Penalised and windowed score at the cell: the maximum over the map."""


def penalized_peak(
    score: np.ndarray,
    boxes: np.ndarray,
    ref_size: tuple[float, float],
    window: np.ndarray,
    params: PenaltyParams,
) -> Peak:
    """Pick the cell the SiamFC/Ocean way (pysot's ``SiamRPNTracker.track``).

    ``score`` (S·S,) and ``boxes`` (4, S·S) as from :func:`decode_ltrb`; ``ref_size`` is
    the given target size in crop pixels. Each cell's score is multiplied by
    ``exp(−(r_c·s_c − 1)·k)``, where ``s_c`` and ``r_c`` (≥ 1) measure the change of
    scale and of aspect ratio from ``ref_size``, then blended with the cosine window.
    """
    ref_w, ref_h = ref_size
    scale_change = _change(_sz(boxes[2], boxes[3]) / _sz(ref_w, ref_h))
    ratio_change = _change((ref_w / ref_h) / (boxes[2] / boxes[3]))
    penalty = np.exp(-(ratio_change * scale_change - 1.0) * params.penalty_k)
    pscore = penalty * score * (1.0 - params.window_influence) + window * params.window_influence
    best = int(np.argmax(pscore))
    return Peak(best, float(score[best]), float(penalty[best]), float(pscore[best]))


def _change(ratio: np.ndarray | float) -> np.ndarray:
    return np.maximum(ratio, 1.0 / ratio)


def _sz(w: np.ndarray | float, h: np.ndarray | float) -> np.ndarray | float:
    pad = (w + h) * 0.5
    return np.sqrt((w + pad) * (h + pad))


def clip_state(
    cx: float, cy: float, w: float, h: float, frame: Frame
) -> tuple[float, float, float, float]:
    """pysot/Ocean's clip of the tracker state: the centre inside ``[0, W]×[0, H]``, each
    side in ``[10, W]`` resp. ``[10, H]``; returned as Python floats (boxes never carry
    numpy scalars)."""
    frame_h, frame_w = frame.shape[:2]
    return (
        float(min(max(cx, 0.0), frame_w)),
        float(min(max(cy, 0.0), frame_h)),
        float(min(max(w, MIN_SIDE), frame_w)),
        float(min(max(h, MIN_SIDE), frame_h)),
    )


class NanoTrack:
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
        self.name = name
        self.params = params
        self.score_scale = SCORE_SCALES[name]
        sessions = open_sessions(model_parts(files), runtime)
        self._template_net = sessions["template"]
        self._search_net = sessions["search"]
        self._head = sessions["head"]
        score_size = self._head.outputs[0].shape[-1]
        if not isinstance(score_size, int):
            raise ModelError(f"{name}: the head's score map has no fixed size ({score_size!r})")
        self.score_size = score_size
        self._window = hanning_window(self.score_size)
        self._template: np.ndarray | None = None
        self._fill = (0, 0, 0)

    def init(self, frame: Frame, box: Box) -> None:
        """Embed the template: a square of side ``round(s_z)`` around ``box``, padded with
        this frame's mean colour, which also pads every later search crop."""
        self._fill = mean_colour(frame)
        side = round(context_side(box.w, box.h))
        crop = siamfc_crop(frame, (box.cx - 0.5, box.cy - 0.5), side, self.EXEMPLAR, self._fill)
        self._template = self._embed(self._template_net, crop)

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
        """Search a square of side ``s_x = s_z·255/127·search_scale`` around ``center``.

        ``search_scale > 1`` widens the search (for the recovery search): the larger
        square is still resized to 255, so the target appears ``search_scale`` times
        smaller than in the template, and predictions are mapped back with the same
        factor. The networks were trained at one scale: up to 1.5 they still localise
        well, at 2 the boxes come out loose (IoU ≈ 0.6 on a still target), at 3 they fail.
        """
        assert self._template is not None, "init() first"
        t0 = time.perf_counter()
        w, h = size
        s_z = context_side(w, h)
        scale = self.EXEMPLAR / s_z / search_scale
        s_x = s_z * (self.INSTANCE / self.EXEMPLAR) * search_scale
        cx0, cy0 = center[0] - 0.5, center[1] - 0.5
        crop = siamfc_crop(frame, (cx0, cy0), round(s_x), self.INSTANCE, self._fill)

        t1 = time.perf_counter()
        features = self._embed(self._search_net, crop)
        logits, ltrb = self._head.run({"input1": self._template, "input2": features})
        infer_s = time.perf_counter() - t1

        score = sigmoid(logits[0, 1] - logits[0, 0]).ravel()  # softmax over 2, foreground = 1
        boxes = decode_ltrb(ltrb[0])
        peak = penalized_peak(score, boxes, (w * scale, h * scale), self._window, self.params)
        dx, dy, pred_w, pred_h = boxes[:, peak.index] / scale
        lr = 1.0 - (1.0 - peak.penalty * peak.score * self.params.lr) ** elapsed
        cx, cy, new_w, new_h = clip_state(
            cx0 + dx, cy0 + dy, w * (1 - lr) + pred_w * lr, h * (1 - lr) + pred_h * lr, frame
        )
        evidence = float(logits[0, 1].flat[peak.index]) - float(logits[0, 0].flat[peak.index])
        return Detection(
            box=Box.from_center(cx + 0.5, cy + 0.5, new_w, new_h),
            score=peak.score,
            confidence=self.score_scale(evidence),
            penalized_score=peak.pscore,
            time_s=time.perf_counter() - t0,
            extras={"peak": float(score.max()), "evidence": evidence, "crop_s": t1 - t0, "infer_s": infer_s},
        )

    @staticmethod
    def _embed(net: Session, crop: np.ndarray) -> np.ndarray:
        """Backbone features of a BGR crop."""
        return net.run({"input": crop_blob(crop)})[0]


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
