"""The Siamese RDs on a real frame with the target moved by known offsets, plus their
post-processing pieces on hand-made inputs.

The frame is DragonBaby #1 (OTB-100, 640×360, target 56×65 at (160, 83)); moving the
whole frame moves the target by exactly the same offset.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from hclt_cli.detectors.base import Detector, get_spec
from hclt_cli.detectors.center_head import MEAN, STD, centred_hann, clip_box
from hclt_cli.detectors.center_head import normalise as _normalise
from hclt_cli.detectors.fear import clamp_box
from hclt_cli.detectors.ocean import (
    PenaltyParams,
    clip_state,
    decode_ltrb,
    hanning_window,
    penalized_peak,
)
from hclt_cli.geometry import Box
from hclt_cli.modelstore import ModelStore
from hclt_cli.runtime.config import RuntimeConfig

RDS = ["nanotrack-v1", "nanotrack-v2", "nanotrack-v3", "vittrack", "fear-xs", "lighttrack-m", "lightfc", "lightfc-w8a8"]
TARGET = Box(160, 83, 56, 65)
FAR = (240.0, 120.0)
"""A move that puts the target ~270 px from where the template was taken."""


def model_files(model_dir: Path, model: str) -> dict[str, Path]:
    """The model's files by role, as the model store hands them to ``hclt`` (LightFC fp32
    from the session's converted cache, the others from ``model_dir``)."""
    return ModelStore.from_env(model_dir).files(model)


@pytest.fixture(scope="module")
def frame(data_root: Path) -> np.ndarray:
    path = data_root / "otb" / "DragonBaby" / "img" / "0001.jpg"
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        pytest.fail(f"cannot read {path}", pytrace=False)
    return image


@pytest.fixture(scope="module", params=RDS)
def detector(request, model_dir: Path, frame: np.ndarray) -> Detector:
    spec = get_spec(request.param)
    built = spec.build(model_files(model_dir, spec.model), RuntimeConfig(intra_op_threads=1))
    built.init(frame, TARGET)
    return built


def moved(frame: np.ndarray, dx: float, dy: float) -> np.ndarray:
    shift = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(
        frame, shift, (frame.shape[1], frame.shape[0]), borderMode=cv2.BORDER_REFLECT
    )


def centre_error(box: Box, dx: float, dy: float) -> float:
    return math.hypot(box.cx - (TARGET.cx + dx), box.cy - (TARGET.cy + dy))


@pytest.mark.parametrize("dx, dy", [(12, -8), (-20, 15)])
def test_refinds_a_shifted_target(detector: Detector, frame: np.ndarray, dx: float, dy: float):
    det = detector.detect(moved(frame, dx, dy), TARGET.center, TARGET.size)
    assert centre_error(det.box, dx, dy) < 6
    assert det.box.iou(TARGET.with_center(TARGET.cx + dx, TARGET.cy + dy)) > 0.7
    assert all(type(v) is float for v in det.box.as_tuple())
    assert 0.5 < det.score <= 1.0
    assert det.penalized_score is not None
    assert det.extras["peak"] >= det.score - 1e-6
    assert 0 < det.extras["infer_s"] <= det.time_s


def test_searches_around_any_given_centre(detector: Detector, frame: np.ndarray):
    """The template was taken 270 px away; only the given centre says where to look."""
    dx, dy = FAR
    det = detector.detect(
        moved(frame, dx, dy), (TARGET.cx + dx + 15, TARGET.cy + dy - 10), TARGET.size
    )
    assert centre_error(det.box, dx, dy) < 8


def test_wider_search_still_finds_the_target(detector: Detector, frame: np.ndarray):
    dx, dy = FAR
    centre = (TARGET.cx + dx + 60, TARGET.cy + dy + 40)
    det = detector.detect(moved(frame, dx, dy), centre, TARGET.size, search_scale=1.5)
    assert centre_error(det.box, dx, dy) < 10
    assert det.box.iou(TARGET.with_center(TARGET.cx + dx, TARGET.cy + dy)) > 0.5


def test_update_keeps_the_first_template(detector: Detector, frame: np.ndarray):
    shifted = moved(frame, 12, -8)
    before = detector.detect(shifted, TARGET.center, TARGET.size)
    detector.update(shifted, Box(0, 0, 30, 30))
    assert detector.detect(shifted, TARGET.center, TARGET.size).box == before.box


def test_vittrack_search_scale_reaches_beyond_the_normal_square(model_dir: Path, frame: np.ndarray):
    """130 px is outside ViTTrack's normal 241 px search square; 1.5× covers it."""
    vit = get_spec("vittrack").build(
        model_files(model_dir, "vittrack_2023"), RuntimeConfig(intra_op_threads=1)
    )
    vit.init(frame, TARGET)
    dx, dy = FAR
    shifted = moved(frame, dx, dy)
    centre = (TARGET.cx + dx + 130, TARGET.cy + dy)
    assert centre_error(vit.detect(shifted, centre, TARGET.size).box, dx, dy) > 60
    assert centre_error(vit.detect(shifted, centre, TARGET.size, search_scale=1.5).box, dx, dy) < 5


def test_lightfc_searches_a_narrower_region_at_the_same_resolution(model_dir: Path, frame: np.ndarray):
    """0.75 of the usual region as a 192-pixel crop: the same target found, the size read
    against the region the head was trained on; a region it has no graphs for is refused."""
    lightfc = get_spec("lightfc").build(model_files(model_dir, "lightfc_fp32"), RuntimeConfig(intra_op_threads=1))
    lightfc.init(frame, TARGET)
    assert lightfc.narrow_region == 0.75
    shifted = moved(frame, 12, -8)
    usual = lightfc.detect(shifted, TARGET.center, TARGET.size)
    narrow = lightfc.detect(shifted, TARGET.center, TARGET.size, search_scale=0.75)
    assert narrow.box.iou(usual.box) > 0.9
    assert centre_error(narrow.box, 12, -8) < 6
    crop, side = lightfc._search_crop(shifted, TARGET.center, TARGET.size, 0.75)
    assert crop.shape[-2:] == (192, 192) and side == math.ceil(math.sqrt(TARGET.w * TARGET.h) * 3.0)
    with pytest.raises(ValueError, match="narrower"):
        lightfc.detect(shifted, TARGET.center, TARGET.size, search_scale=0.5)


@pytest.mark.parametrize("name", [rd for rd in RDS if rd != "lightfc"])
def test_the_other_rds_have_no_narrow_search(model_dir: Path, name: str):
    spec = get_spec(name)
    assert spec.build(model_files(model_dir, spec.model), RuntimeConfig(intra_op_threads=1)).narrow_region is None


def test_decode_ltrb_grid():
    for size, first in ((16, -128), (15, -112)):
        ltrb = np.ones((4, size, size), np.float32)
        boxes = decode_ltrb(ltrb)
        assert boxes.shape == (4, size * size)
        assert boxes[0, 0] == first and boxes[1, 0] == first  # top-left cell
        assert boxes[0, 1] == first + 16 and boxes[1, 1] == first  # row-major
        assert boxes[2, 0] == 2 and boxes[3, 0] == 2
    centre = decode_ltrb(
        np.array([2, 1, 4, 5], np.float32).reshape(4, 1, 1) * np.ones((4, 16, 16), np.float32)
    )
    assert tuple(centre[:, 8 * 16 + 8]) == (
        1.0,
        2.0,
        6.0,
        6.0,
    )  # cell (8, 8) sits on the crop centre


def test_penalized_peak_prefers_keeping_the_shape():
    params = PenaltyParams(window_influence=0.0, penalty_k=0.15, lr=0.4)
    boxes = np.array([[0.0, 16.0], [0.0, 0.0], [100.0, 50.0], [100.0, 50.0]])
    peak = penalized_peak(np.array([0.9, 0.85]), boxes, (50.0, 50.0), np.ones(2), params)
    assert peak.index == 1 and peak.penalty == pytest.approx(1.0) and peak.score == 0.85


def test_the_shape_penalty_spreads_over_the_frames_since_the_size_was_the_rds_own():
    """After ``elapsed`` frames (the hybrid's FD kept the RD's size meanwhile) a change
    of shape is penalised as that many per-frame changes of its ``elapsed``-th root: the
    cell that doubled its size, which loses right after an RD frame, wins after eight."""
    params = PenaltyParams(window_influence=0.0, penalty_k=0.15, lr=0.4)
    boxes = np.array([[0.0, 16.0], [0.0, 0.0], [100.0, 50.0], [100.0, 50.0]])
    scores = np.array([0.9, 0.85])
    at_once = penalized_peak(scores, boxes, (50.0, 50.0), np.ones(2), params)
    later = penalized_peak(scores, boxes, (50.0, 50.0), np.ones(2), params, elapsed=8)
    assert at_once.index == 1 and later.index == 0
    assert later.penalty == pytest.approx(math.exp(-(2.0 ** (1 / 8) - 1.0) * 0.15))  # twice the size


def test_penalized_peak_window_favours_the_centre():
    params = PenaltyParams(window_influence=0.5, penalty_k=0.15, lr=0.4)
    window = hanning_window(16)
    boxes = np.tile(np.array([[0.0], [0.0], [50.0], [50.0]]), (1, 256))
    peak = penalized_peak(np.full(256, 0.8), boxes, (50.0, 50.0), window, params)
    assert window[peak.index] == window.max()
    assert peak.pscore == pytest.approx(0.4 + 0.5 * window.max())


def test_windows():
    hann = hanning_window(15).reshape(15, 15)
    assert hann[0, 0] == 0 and hann[7, 7] == 1
    centred = centred_hann(16)
    assert (
        centred.min() > 0
        and np.allclose(centred, centred.T)
        and np.allclose(centred, centred[::-1, ::-1])
    )


def test_clips():
    frame = np.zeros((100, 200, 3), np.uint8)
    assert clip_state(-5, 120, 4, 300, frame) == (0, 100, 10, 100)
    assert all(type(v) is float for v in clip_state(*np.float32([5, 6, 20, 30]), frame))
    assert clip_box(195, -20, 30, 25, frame, 10.0) == Box(190, 0, 10, 10)
    assert clamp_box(-10.5, 20.7, 30.2, 1.0, frame) == (0, 20, 30, 3)
    assert clamp_box(199.0, 50.0, 1.0, 5.0, frame) == (197, 50, 3, 5)


def test_vittrack_input_is_imagenet_normalised_rgb():
    crop = np.random.default_rng(2).integers(0, 256, (256, 256, 3), dtype=np.uint8)
    expected = (crop[:, :, ::-1] / 255.0 - MEAN) / STD
    np.testing.assert_allclose(_normalise(crop)[0], expected.transpose(2, 0, 1), atol=1e-5)
