"""The strongest FAST corners found at a raised threshold are FAST's at the configured one."""

import cv2
import numpy as np
import pytest

from hclt_cli.loop.corners import StrongestCorners


def _strongest(gray, mask, threshold, limit):
    """FAST at ``threshold`` on the whole image, all corners, then the strongest ``limit``
    (stable: ties in scan order)."""
    keypoints = cv2.FastFeatureDetector.create(threshold, nonmaxSuppression=True).detect(gray, mask)
    scores = np.array([kp.response for kp in keypoints])
    order = np.argsort(-scores, kind="stable")[:limit]
    return np.array([keypoints[i].pt for i in order], np.float32).reshape(-1, 2)


def _scene(seed, blur):
    """A textured frame: blurred noise with a few flat and a few sharp rectangles, so that
    corner scores spread and tie."""
    rng = np.random.default_rng(seed)
    gray = cv2.GaussianBlur(rng.integers(0, 256, (240, 320), np.uint8), (blur, blur), 0)
    for _ in range(6):
        x, y = rng.integers(0, 280), rng.integers(0, 200)
        gray[y:y + 30, x:x + 40] = rng.integers(0, 256)
    return gray


@pytest.mark.parametrize("limit", [1, 20, 80, 400])
def test_a_sequence_of_frames_gets_the_corners_the_configured_threshold_finds(limit):
    corners = StrongestCorners(12)
    mask = np.zeros((240, 320), np.uint8)
    mask[20:220, 30:300] = 255
    raised = 0
    for seed, blur in enumerate((3, 3, 5, 3, 7, 3, 5, 5, 9, 3)):
        gray = _scene(seed, blur)
        guess = corners._guess
        found = corners.find(gray, mask, limit)
        np.testing.assert_array_equal(found, _strongest(gray, mask, 12, limit))
        raised += guess > 12
    assert raised >= 5  # the raised threshold was tried, not only the configured one


def test_too_few_corners_at_the_guess_falls_back_to_the_configured_threshold():
    corners = StrongestCorners(12)
    sharp, flat = _scene(0, 3), cv2.GaussianBlur(_scene(1, 3), (15, 15), 0)
    corners.find(sharp, None, 50)
    assert corners._guess > 12
    found = corners.find(flat, None, 50)  # fewer than 50 corners even at 12 on the blurred frame
    np.testing.assert_array_equal(found, _strongest(flat, None, 12, 50))
    assert 0 < len(found) < 50
    assert corners._guess == 12  # and the next frame starts at the configured threshold
