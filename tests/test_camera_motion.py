"""Camera-induced motion: the background's shift, per frame, also when frames were skipped."""

import cv2
import numpy as np
import pytest

from hclt_cli.geometry import Box
from hclt_cli.loop.camera_motion import CameraMotion
from hclt_cli.loop.tracker import HCLTracker
from hclt_cli.params import HCLTParams
from tests.test_loop import Scripted

TARGET = Box(150, 110, 20, 20)


def _scene(shift_x: float) -> np.ndarray:
    """A textured background panned ``shift_x`` pixels to the right."""
    rng = np.random.default_rng(3)
    texture = cv2.GaussianBlur((rng.random((240, 400)) * 255).astype(np.uint8), (5, 5), 1.5)
    moved = cv2.warpAffine(texture, np.float32([[1, 0, shift_x], [0, 1, 0]]), (400, 240),
                           borderMode=cv2.BORDER_REFLECT)
    return cv2.cvtColor(moved[:, 40:360], cv2.COLOR_GRAY2BGR)


@pytest.mark.parametrize("dt", [1, 3, 5])
def test_the_background_shift_is_divided_over_the_frames_it_spans(dt):
    camera = CameraMotion()
    assert np.array_equal(camera.estimate(_scene(0.0), TARGET), np.zeros(3))  # nothing to compare yet
    v = camera.estimate(_scene(6.0), TARGET, dt=dt)  # 6 px of pan over dt frames
    assert v[0] == pytest.approx(6.0 / dt, abs=0.1) and v[1] == pytest.approx(0.0, abs=0.1)
    assert camera.inliers >= 6


def test_a_skipped_frame_moves_the_search_by_the_pan_once():
    """A live sampler skipped four frames of a 2 px/frame pan: the search moves 8 px with
    the camera, not 8 px for every one of the frames between."""
    rd, fd = Scripted("rd"), Scripted("fd")
    loop = HCLTracker(rd, fd, HCLTParams().with_values({"observer.camera_motion": True, "use_feedforward": "off"}))
    loop.init(_scene(0.0), TARGET, frame_index=0)
    rec = loop.step(_scene(8.0), frame_index=4)
    assert rec.search_cx - TARGET.cx == pytest.approx(8.0, abs=0.5)
