"""The Fast Detector (KCF) on synthetic textures with known motion."""

from __future__ import annotations

import math
import time

import cv2
import numpy as np
import pytest

from hclt_cli.detectors.base import Detector, get_spec
from hclt_cli.detectors.kcf import KCF, KCFParams
from hclt_cli.errors import ConfigError, InputError
from hclt_cli.geometry import Box
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.trackers import DetectorTracker


def texture(seed: int, shape: tuple[int, int] = (240, 320), blur: float = 2.0) -> np.ndarray:
    """Smooth random texture, float32, mean 128 and std 50 like a natural image."""
    rng = np.random.default_rng(seed)
    t = cv2.GaussianBlur(rng.uniform(0, 255, shape).astype(np.float32), (0, 0), blur)
    return (t - t.mean()) / t.std() * 50.0 + 128.0


def to_frame(gray: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(np.clip(gray, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def shifted(gray: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """The texture moved by (dx, dy) pixels, sub-pixel by bilinear interpolation."""
    m = np.float32([[1, 0, dx], [0, 1, dy]])
    h, w = gray.shape
    moved = cv2.warpAffine(gray, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return to_frame(moved)


BOX = Box(140.0, 100.0, 40.0, 30.0)


def trained(gray: np.ndarray, box: Box = BOX, **params: float) -> KCF:
    kcf = KCF(KCFParams(**params))
    kcf.init(to_frame(gray), box)
    return kcf


@pytest.mark.parametrize("dx, dy", [(0.3, -0.6), (2.5, 1.25), (-4.0, 3.0), (7.6, -5.2)])
def test_finds_a_known_translation(dx: float, dy: float) -> None:
    gray = texture(0)
    kcf = trained(gray)
    det = kcf.detect(shifted(gray, dx, dy), BOX.center, BOX.size)
    assert abs(det.box.cx - (BOX.cx + dx)) < 0.5
    assert abs(det.box.cy - (BOX.cy + dy)) < 0.5


def test_subpixel_motion_is_not_quantised() -> None:
    gray = texture(1)
    kcf = trained(gray)
    found = [
        kcf.detect(shifted(gray, d, 0.0), BOX.center, BOX.size).box.cx - BOX.cx
        for d in (0.25, 0.5, 0.75)
    ]
    assert found == sorted(found)
    assert np.allclose(found, [0.25, 0.5, 0.75], atol=0.2)


def test_searches_around_the_given_center() -> None:
    gray = texture(2)
    kcf = trained(gray)
    det = kcf.detect(to_frame(gray), (BOX.cx + 9.0, BOX.cy - 6.0), BOX.size)
    assert math.hypot(det.box.cx - BOX.cx, det.box.cy - BOX.cy) < 0.5


def test_peak_is_high_on_the_target_and_low_on_an_unrelated_texture() -> None:
    gray = texture(3)
    kcf = trained(gray)
    on_target = kcf.detect(shifted(gray, 1.5, -1.0), BOX.center, BOX.size)
    elsewhere = kcf.detect(to_frame(texture(4)), BOX.center, BOX.size)
    assert on_target.score > 0.8
    assert elsewhere.score < 0.4


def test_psr_is_higher_on_the_target_than_on_noise() -> None:
    gray = texture(5)
    kcf = trained(gray)
    noise = np.random.default_rng(6).integers(0, 256, gray.shape, dtype=np.uint8)
    on_target = kcf.detect(shifted(gray, -2.0, 1.0), BOX.center, BOX.size)
    on_noise = kcf.detect(to_frame(noise.astype(np.float32)), BOX.center, BOX.size)
    assert on_target.extras["psr"] > 20.0
    assert on_noise.extras["psr"] < 8.0


def test_detect_keeps_the_trained_size_whatever_size_is_asked() -> None:
    gray = texture(7)
    kcf = trained(gray)
    for size in [(10.0, 10.0), (200.0, 120.0), BOX.size]:
        det = kcf.detect(to_frame(gray), BOX.center, size)
        assert det.box.size == BOX.size


def test_update_with_rate_one_at_a_new_size_changes_the_box_size() -> None:
    gray = texture(8)
    kcf = trained(gray)
    bigger = BOX.with_size(60.0, 45.0)
    kcf.update(to_frame(gray), bigger, rate=1.0)
    det = kcf.detect(shifted(gray, 2.0, 1.0), BOX.center, BOX.size)
    assert det.box.size == (60.0, 45.0)
    assert abs(det.box.cx - (BOX.cx + 2.0)) < 0.5 and abs(det.box.cy - (BOX.cy + 1.0)) < 0.5


def test_partial_update_at_a_slightly_new_size_blends_on_the_same_grid() -> None:
    # The loop re-trains from RD boxes whose size jitters by a few percent: the blended
    # model must keep working at the new size (the template grid does not change).
    gray = texture(9)
    kcf = trained(gray)
    kcf.update(to_frame(gray), BOX.with_size(42.0, 31.5))
    det = kcf.detect(shifted(gray, -1.5, 2.0), BOX.center, BOX.size)
    assert det.box.size == (42.0, 31.5)
    assert det.score > 0.8
    assert abs(det.box.cx - (BOX.cx - 1.5)) < 0.5 and abs(det.box.cy - (BOX.cy + 2.0)) < 0.5


def test_rate_one_replaces_the_model_and_default_rate_only_blends() -> None:
    old, new = texture(10), texture(11)
    blended, reset = trained(old), trained(old)
    blended.update(to_frame(new), BOX)
    reset.update(to_frame(new), BOX, rate=1.0)
    assert blended.detect(to_frame(old), BOX.center, BOX.size).score > 0.8
    assert reset.detect(to_frame(old), BOX.center, BOX.size).score < 0.4
    assert reset.detect(to_frame(new), BOX.center, BOX.size).score > 0.95


def test_box_partly_outside_the_frame() -> None:
    gray = texture(12)
    box = Box(-15.0, -10.0, 40.0, 30.0)
    kcf = trained(gray, box)
    det = kcf.detect(shifted(gray, 2.0, 1.5), box.center, box.size)
    assert abs(det.box.cx - (box.cx + 2.0)) < 0.5 and abs(det.box.cy - (box.cy + 1.5)) < 0.5


def test_box_entirely_outside_the_frame_still_answers() -> None:
    gray = texture(13)
    kcf = trained(gray)
    det = kcf.detect(to_frame(gray), (-500.0, 900.0), BOX.size)
    assert det.box.is_finite() and math.isfinite(det.score) and math.isfinite(det.extras["psr"])


def test_tiny_box() -> None:
    gray = texture(14, blur=0.8)
    box = Box(150.0, 110.0, 4.0, 3.0)
    kcf = trained(gray, box)
    det = kcf.detect(shifted(gray, 1.0, -0.5), box.center, box.size)
    assert abs(det.box.cx - (box.cx + 1.0)) < 0.5 and abs(det.box.cy - (box.cy - 0.5)) < 0.5


def test_large_box_in_a_large_frame() -> None:
    gray = texture(15, shape=(720, 1280), blur=3.0)
    box = Box(500.0, 250.0, 300.0, 220.0)
    kcf = trained(gray, box)
    det = kcf.detect(shifted(gray, 12.4, -7.7), box.center, box.size)
    # One template pixel is ~12 image pixels here: 1.5 px is an eighth of it.
    assert abs(det.box.cx - (box.cx + 12.4)) < 1.5 and abs(det.box.cy - (box.cy - 7.7)) < 1.5


def test_grayscale_frames_are_accepted() -> None:
    gray = texture(16)
    kcf = KCF()
    kcf.init(np.clip(gray, 0, 255).astype(np.uint8), BOX)
    moved = cv2.cvtColor(shifted(gray, 1.0, 1.0), cv2.COLOR_BGR2GRAY)
    det = kcf.detect(moved, BOX.center, BOX.size)
    assert abs(det.box.cx - (BOX.cx + 1.0)) < 0.5


def test_tracks_a_slowly_moving_target_over_50_frames() -> None:
    # A textured background at half the target's contrast: at equal contrast the static
    # background holds the filter back (the two response peaks merge), a known CF limit.
    background = 128.0 + 0.5 * (texture(17, shape=(240, 320), blur=3.0) - 128.0)
    target = texture(18, shape=(30, 40), blur=1.5)
    tracker = DetectorTracker(KCF())
    for k in range(50):
        x, y = 100.0 + 1.6 * k, 90.0 + 12.0 * math.sin(k / 8.0)
        scene = background.copy()
        m = np.float32([[1, 0, x], [0, 1, y]])
        cv2.warpAffine(
            target,
            m,
            (320, 240),
            dst=scene,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_TRANSPARENT,
        )
        truth = Box(x, y, 40.0, 30.0)
        if k == 0:
            tracker.init(to_frame(scene), truth)
            continue
        result = tracker.track(to_frame(scene))
        assert result.box.iou(truth) > 0.7, f"frame {k}: {result.box} vs {truth}"


def test_detection_records_its_time() -> None:
    """The time of the call itself: more than nothing, no more than the call took as
    timed around it (a fixed bound would depend on the machine and its load)."""
    gray = texture(19)
    kcf, frame = trained(gray), to_frame(gray)
    t0 = time.perf_counter()
    det = kcf.detect(frame, BOX.center, BOX.size)
    around = time.perf_counter() - t0
    assert 0.0 < det.time_s <= around


def test_bad_boxes_and_rates_are_refused() -> None:
    frame = to_frame(texture(20))
    kcf = KCF()
    with pytest.raises(InputError):
        kcf.init(frame, Box(10.0, 10.0, 0.0, 5.0))
    with pytest.raises(InputError):
        kcf.init(frame, Box(float("nan"), 10.0, 5.0, 5.0))
    with pytest.raises(RuntimeError):
        kcf.detect(frame, (50.0, 50.0), (10.0, 10.0))
    kcf.init(frame, BOX)
    with pytest.raises(ValueError):
        kcf.update(frame, BOX, rate=1.5)


@pytest.mark.parametrize(
    "bad", [{"padding": 1.0}, {"interp_factor": 1.5}, {"template_size": 8}, {"psr_exclusion": 16}]
)
def test_impossible_parameters_are_a_config_error(bad: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        KCFParams(**bad)


def test_registered_as_the_fast_detector() -> None:
    spec = get_spec("kcf")
    assert spec.kind == "fd" and spec.model is None
    detector = spec.build(None, RuntimeConfig())
    assert isinstance(detector, KCF) and isinstance(detector, Detector)


@pytest.mark.parametrize("box", [
    BOX,                                  # inside
    Box(2.3, 5.7, 40.0, 30.0),            # its crop reaches past the top-left corner
    Box(300.4, 220.2, 30.0, 25.0),        # partly outside, bottom right
    Box(150.5, 80.25, 3.0, 2.0),          # tiny
    Box(60.0, 20.0, 150.0, 140.0),        # large: its crop is halved before the resize
    Box(-30.0, 100.0, 20.0, 20.0),        # outside the left edge: the edge is replicated
])
def test_training_on_the_footprint_alone_is_training_on_the_frame(box: Box) -> None:
    """The loop keeps a copy of only :meth:`KCF.footprint` for a deferred training; the
    model trained on that copy must be the model trained on the whole frame, bit for bit."""
    from hclt_cli.loop.fd_training import _kept

    frame = to_frame(texture(7))
    whole, part = KCF(), KCF()
    whole.update(frame, box, rate=1.0)
    crop, moved = _kept(frame, box, part.footprint(box))
    assert crop.size < frame.size or box.w > 100
    part.update(crop, moved, rate=1.0)
    assert part.size == whole.size
    for mine, theirs in ((part._xf, whole._xf), (part._alphaf, whole._alphaf)):
        assert mine is not None and theirs is not None and np.array_equal(mine, theirs)


def test_the_footprint_holds_every_pixel_for_boxes_of_any_size_and_place() -> None:
    """The same, for 300 boxes drawn at random (sizes 1-200 px, any aspect, centres from
    outside the frame to its far side, sub-pixel positions)."""
    from hclt_cli.loop.fd_training import _kept

    rng = np.random.default_rng(11)
    frame = to_frame(texture(3))
    h, w = frame.shape[:2]
    for _ in range(300):
        bw, bh = np.exp(rng.uniform(0, math.log(200), 2))
        box = Box.from_center(float(rng.uniform(-40, w + 40)), float(rng.uniform(-40, h + 40)), float(bw), float(bh))
        whole, part = KCF(), KCF()
        whole.update(frame, box, rate=1.0)
        part.update(*_kept(frame, box, part.footprint(box)), rate=1.0)
        assert np.array_equal(part._alphaf, whole._alphaf), box
