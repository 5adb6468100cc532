"""Q_inst, its EMA with warm-up, and the LOST/NORMAL hysteresis, by hand."""

import math

import numpy as np
import pytest

from hclt_cli.geometry import Box
from hclt_cli.loop.quality import (
    HistogramSimilarity,
    Hysteresis,
    QualityScore,
    TrackState,
    decimated,
    instantaneous_quality,
)
from hclt_cli.params import HysteresisParams, QualityParams


def test_q_inst_three_factors():
    q, c, h, r = instantaneous_quality(c_det=0.3, h_k=0.6, delta_rf=-0.4, theta_p=0.6, lam=0.5)
    assert c == pytest.approx(0.5)
    assert h == pytest.approx(0.8)
    assert r == pytest.approx(math.exp(-0.2))
    assert q == pytest.approx(0.5 * 0.8 * math.exp(-0.2))


def test_q_inst_clips_and_ignores_gains():
    q, c, _, r = instantaneous_quality(c_det=0.9, h_k=1.0, delta_rf=+0.5, theta_p=0.6, lam=0.5)
    assert c == 1.0 and r == 1.0 and q == 1.0
    q, c, _, _ = instantaneous_quality(c_det=-0.2, h_k=0.5, delta_rf=0.0, theta_p=0.6, lam=0.5)
    assert c == 0.0 and q == 0.0


def test_ema_and_warmup_floor():
    qs = QualityScore(QualityParams(beta=0.8, warmup_frames=2, warmup_floor=0.9, q0=1.0))
    # frame 1 (warm-up): EMA 0.8·1 + 0.2·0 = 0.8, floored to 0.9
    assert qs.step(0.0, 0.0, 0.0).q_t == pytest.approx(0.9)
    # frame 2 (warm-up): 0.8·0.9 = 0.72 → 0.9
    assert qs.step(0.0, 0.0, 0.0).q_t == pytest.approx(0.9)
    # frame 3: no floor: 0.8·0.9 + 0.2·(1·0.75·1) = 0.87
    terms = qs.step(0.6, 0.5, 0.0)
    assert terms.q_inst == pytest.approx(0.75)
    assert terms.q_t == pytest.approx(0.72 + 0.15)
    # frame 4: 0.8·0.87 = 0.696
    assert qs.step(0.0, 1.0, 0.0).q_t == pytest.approx(0.696)


def test_restart_sets_q_t_and_nan_leaves_it():
    q = QualityScore(QualityParams(warmup_frames=0))
    q.step(0.06, 0.0, 0.0)  # Q_t = 0.8·1 + 0.2·(0.1·0.5) = 0.81
    q.restart(0.72)
    assert q.q_t == 0.72
    q.restart(math.nan)
    assert q.q_t == 0.72
    q.step(0.6, 1.0, 0.0)  # Q_inst = 1: Q_t = 0.8·0.72 + 0.2 = 0.776
    assert q.q_t == pytest.approx(0.776)


def test_hysteresis_needs_n_bad_consecutive_frames():
    hy = Hysteresis(HysteresisParams(theta_bad=0.3, theta_good=0.5, n_bad=3, m_good=2))
    for q in (0.1, 0.1, 0.4, 0.1, 0.1):  # a good frame resets the run
        assert hy.step(q) is TrackState.NORMAL
    assert hy.step(0.29) is TrackState.LOST


def test_hysteresis_needs_m_good_consecutive_frames_and_theta_good_is_inclusive():
    hy = Hysteresis(HysteresisParams(theta_bad=0.3, theta_good=0.5, n_bad=1, m_good=2))
    assert hy.step(0.0) is TrackState.LOST
    assert hy.step(0.5) is TrackState.LOST
    assert hy.step(0.49) is TrackState.LOST  # run broken
    assert hy.step(0.5) is TrackState.LOST
    assert hy.step(0.7) is TrackState.NORMAL


def test_hysteresis_holds_while_not_counting():
    hy = Hysteresis(HysteresisParams(n_bad=1))
    assert hy.step(0.0, counting=False) is TrackState.NORMAL
    assert hy.bad_run == 0


def test_paper_defaults():
    q, h = QualityParams(), HysteresisParams()
    assert (q.beta, q.theta_p, q.lam, q.rf_window, q.rf_lookback, q.warmup_frames) == (
        0.8,
        0.6,
        0.5,
        15,
        10,
        20,
    )
    assert (h.theta_bad, h.theta_good, h.n_bad, h.m_good) == (0.3, 0.5, 8, 3)


def _textured(seed: int, colour: tuple[int, int, int]) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.zeros((100, 100, 3), np.uint8)
    img[:] = colour
    img[20:80, 20:80] = rng.integers(0, 255, (60, 60, 3))
    return img


def test_histogram_similarity_same_vs_different():
    frame = _textured(0, (0, 0, 200))
    hs = HistogramSimilarity(QualityParams())
    box = Box(20, 20, 60, 60)
    hs.set_template(frame, box)
    assert hs.similarity(frame, box) == pytest.approx(1.0, abs=1e-6)
    red = np.zeros_like(frame)
    red[:] = (0, 0, 255)
    assert hs.similarity(red, box) < 0.3
    assert hs.similarity(frame, Box(500, 500, 10, 10)) == 0.0


def test_decimated_picks_the_pixels_of_the_strided_slice():
    """The histogram's subsampling takes OpenCV's resize where it can: it must give
    exactly ``frame[y1:y2:step, x1:x2:step]`` (colour and gray, regions at the frame's
    edges, where the widened region would not fit, and steps of 1)."""
    rng = np.random.default_rng(5)
    for trial in range(400):
        rows, cols = (int(v) for v in rng.integers(2, 120, 2))
        frame = rng.integers(0, 256, (rows, cols, 3) if trial % 3 else (rows, cols), np.uint8)
        x1, y1 = int(rng.integers(0, cols - 1)), int(rng.integers(0, rows - 1))
        x2, y2 = int(rng.integers(x1 + 1, cols + 1)), int(rng.integers(y1 + 1, rows + 1))
        step = int(rng.integers(1, 12))
        got = decimated(frame, (x1, y1, x2, y2), step)
        assert got.flags.c_contiguous
        np.testing.assert_array_equal(got, frame[y1:y2:step, x1:x2:step], err_msg=f"trial {trial}")

