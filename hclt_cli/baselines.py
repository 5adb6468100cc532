"""OpenCV's own trackers as baselines: ``cv2-nano`` (TrackerNano, NanoTrack v2 weights),
``cv2-vit`` (TrackerVit, ViTTrack 2023) and ``cv2-mil`` (TrackerMIL).

They are run as OpenCV ships them — its own crops, hyper-parameters and, for TrackerVit,
its lost gate — so that ``hclt eval`` compares our RDs and the closed loop with what a
user gets from ``cv2`` out of the box. OpenCV's dnn accepts the fixed-input NanoTrack
backbone as is, so ``cv2-nano`` takes the same upstream files as ``nanotrack-v2``.

Scores: TrackerNano and TrackerVit report ``getTrackingScore()``, which in both is the
penalised/windowed score that chose the box (our RDs report the raw one as ``score``).
TrackerMIL has no score, so it reports 1.0 while tracking. Whenever ``update()`` returns
False (TrackerVit below its 0.2 threshold) the result is ``lost`` and its score 0, the
long-term convention of :class:`~hclt_cli.tracking.TrackResult`, and the box is OpenCV's
last one.

Boxes: OpenCV trackers take and return integer ``Rect``\\s; the given float box is
rounded on the way in and the returned one converted to a float :class:`Box`.
"""

from __future__ import annotations

import time
from typing import Any

import cv2

from hclt_cli.detectors.base import Frame
from hclt_cli.errors import InputError
from hclt_cli.geometry import Box
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.tracking import TrackResult, register_tracker


class OpenCVTracker:
    """A ``cv2.Tracker`` behind hclt's :class:`~hclt_cli.tracking.Tracker` contract.

    ``scored``: whether the tracker has ``getTrackingScore()``.
    """

    def __init__(self, name: str, tracker: Any, *, scored: bool, min_side: int | None = None) -> None:
        self.name = name
        self._tracker = tracker
        self._scored = scored
        self._min_side = min_side

    def init(self, frame: Frame, box: Box) -> None:
        rect = tuple(round(v) for v in box.as_tuple())
        if self._min_side is not None:
            _check_inside(self.name, rect, frame, self._min_side)
        self._tracker.init(frame, rect)

    def track(self, frame: Frame) -> TrackResult:
        t0 = time.perf_counter()
        ok, rect = self._tracker.update(frame)
        elapsed = time.perf_counter() - t0
        if not ok:
            score = 0.0
        elif self._scored:
            score = float(self._tracker.getTrackingScore())
        else:
            score = 1.0
        return TrackResult(Box(*(float(v) for v in rect)), score, elapsed, lost=not ok)


def _check_inside(name: str, rect: tuple[int, ...], frame: Frame, min_side: int) -> None:
    """An :class:`InputError` unless ``rect`` lies wholly inside ``frame`` and is at least
    ``min_side`` pixels each way."""
    x, y, w, h = rect
    height, width = frame.shape[:2]
    if w < min_side or h < min_side:
        raise InputError(f"{name} needs a first box of at least {min_side}x{min_side} px, got {w}x{h}")
    if x < 0 or y < 0 or x + w > width or y + h > height:
        raise InputError(f"{name} needs a first box wholly inside the {width}x{height} frame, got "
                         f"{x},{y},{w},{h}")


def _opencv(name: str, runtime: RuntimeConfig, tracker: Any, *, scored: bool,
            min_side: int | None = None) -> OpenCVTracker:
    """Apply the runtime's OpenCV thread budget (OpenCV's dnn runs the networks) and wrap."""
    runtime.apply_opencv()
    return OpenCVTracker(name, tracker, scored=scored, min_side=min_side)


@register_tracker("cv2-nano", "OpenCV TrackerNano with the NanoTrack v2 weights (baseline)")
def cv2_nano(store: Any, runtime: RuntimeConfig) -> OpenCVTracker:
    files = store.files("nanotrack_v2")
    params = cv2.TrackerNano.Params()
    params.backbone = str(files["backbone"])
    params.neckhead = str(files["head"])
    return _opencv("cv2-nano", runtime, cv2.TrackerNano.create(params), scored=True)


@register_tracker("cv2-vit", "OpenCV TrackerVit with the ViTTrack 2023 weights (baseline)")
def cv2_vit(store: Any, runtime: RuntimeConfig) -> OpenCVTracker:
    params = cv2.TrackerVit.Params()
    params.net = str(store.files("vittrack_2023")["vitTracker"])
    return _opencv("cv2-vit", runtime, cv2.TrackerVit.create(params), scored=True)


MIL_MIN_SIDE = 5
"""OpenCV's TrackerMIL never returns from ``init`` on a box 1 px wide or high, or as
small as 4×4 px, and fails with ``bad_alloc`` or an assertion on a box that leaves the
frame (measured with OpenCV 5.1); from 5×5 px inside the frame it starts. So ``cv2-mil`` refuses
the others before OpenCV sees them."""


@register_tracker("cv2-mil", "OpenCV TrackerMIL, no model (baseline)")
def cv2_mil(store: Any, runtime: RuntimeConfig) -> OpenCVTracker:
    return _opencv("cv2-mil", runtime, cv2.TrackerMIL.create(), scored=False, min_side=MIL_MIN_SIDE)
