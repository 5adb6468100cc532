"""The FFT blur metric on synthetic images, then the sampler's blur rule on real frames.

The real-data test plays the first 100 consecutive frames of each sequence listed in
the ``index.csv`` of ``HCLT_DATA_ROOT`` through :class:`~hclt_cli.io.sampler.BlurGate` with the default
:class:`~hclt_cli.params.SamplerParams`, after replacing about a fifth of them, in runs of
1 to 3, by blurred copies: Gaussian σ = 3, or a 15-px line kernel (motion blur) at 0°,
45° or 90°. The gate must drop the blurred frames and keep the sharp ones. Run with
``pytest tests/test_blur.py -s`` to see the per-sequence table.

"Sharp" means as recorded: a few of the recorded frames carry real motion blur, a zoom
that defocuses the view or spray that hides detail (MotorRolling, DragonBaby,
dtb70_Surfing06), and the gate drops some of those too. They count as false drops here,
which is why the per-sequence bound on sharp frames dropped is looser than the overall one.
"""

from __future__ import annotations

import csv
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from hclt_cli.eval.datasets import Sequence, discover, read_frame
from hclt_cli.io.blur import _downscale, _fft_side, blur_metric
from hclt_cli.io.sampler import BlurGate
from hclt_cli.params import SamplerParams

Row = tuple[str | None, float, float, float | None, bool]
"""One frame of a stream: (blur kind or None, B_fft of the sharp frame, B_fft of what
was played, the gate's reference median (None in warm-up), kept)."""
FRAMES = 100
"""Consecutive frames per sequence (all of them where a sequence has fewer)."""
SHARP_START = 8
"""Frames at the start of a stream left sharp, so that the gate's warm-up (during which
it drops nothing by the ratio, by design) is not counted as missed blur."""


def line_kernel(length: int, angle: float) -> np.ndarray:
    kernel = np.zeros((length, length), np.float32)
    kernel[length // 2, :] = 1.0
    centre = ((length - 1) / 2, (length - 1) / 2)
    kernel = cv2.warpAffine(kernel, cv2.getRotationMatrix2D(centre, angle, 1.0), (length, length))
    return kernel / kernel.sum()


BLURS = {
    "gaussian-3": lambda im: cv2.GaussianBlur(im, (0, 0), 3),
    **{f"line-15-{a}": (lambda im, a=a: cv2.filter2D(im, -1, line_kernel(15, a))) for a in (0, 45, 90)},
}


def test_a_flat_frame_has_no_detail_and_noise_is_all_detail():
    assert blur_metric(np.full((90, 160, 3), 77, np.uint8)) == 1.0
    assert blur_metric(np.full((720, 1280, 3), 200, np.uint8)) == 1.0
    noise = np.random.default_rng(0).integers(0, 256, (90, 160, 3), dtype=np.uint8)
    assert blur_metric(noise) < 0.2


def test_gray_and_bgr_frames_score_alike():
    gray = np.random.default_rng(1).integers(0, 256, (720, 1280), dtype=np.uint8)
    gray = cv2.GaussianBlur(gray, (0, 0), 1.5)
    bgr = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    assert blur_metric(gray) == pytest.approx(blur_metric(bgr), abs=1e-3)
    small = gray[:120, :200]
    assert blur_metric(small) == pytest.approx(blur_metric(cv2.cvtColor(small, cv2.COLOR_GRAY2BGR)), abs=1e-3)


def test_frames_of_any_shape_are_reduced_to_fft_friendly_sides():
    rng = np.random.default_rng(2)
    for shape in [(681, 1210), (96, 128), (256, 324), (1080, 1920), (7, 5000)]:
        value = blur_metric(rng.integers(0, 256, shape, dtype=np.uint8))
        assert 0.0 <= value < 0.5, shape
    assert [_fft_side(n) for n in (302, 170, 151, 128, 7)] == [300, 162, 150, 128, 6]
    assert _downscale(np.zeros((720, 1280, 3), np.uint8), 320).shape == (180, 320)
    assert _downscale(np.zeros((681, 1210), np.uint8), 320).shape == (162, 300)
    assert _downscale(np.zeros((96, 128), np.uint8), 320).shape == (96, 128)
    with pytest.raises(ValueError, match="at least 8"):
        blur_metric(np.zeros((10, 10), np.uint8), size=4)
    with pytest.raises(ValueError, match="too small"):
        blur_metric(np.zeros((3, 10), np.uint8))


def plain_b_fft(image: np.ndarray, size: int, radius: float) -> float:
    """The definition, spelled out on the full complex spectrum in float64."""
    small = _downscale(image, size).astype(np.float64)
    h, w = small.shape
    hy = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(h) / h)
    hx = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(w) / w)
    magnitude = np.abs(np.fft.fft2((small - small.mean()) * np.outer(hy, hx)))
    magnitude[0, 0] = 0.0
    disc = np.hypot(np.fft.fftfreq(h)[:, None], np.fft.fftfreq(w)[None, :]) <= radius / 2
    return float(magnitude[disc].sum() / magnitude.sum())


def test_the_packed_half_spectrum_gives_the_full_spectrum_s_value():
    rng = np.random.default_rng(3)
    for shape in [(720, 1280, 3), (96, 128), (256, 324), (681, 1210, 3), (9, 3000)]:
        image = cv2.GaussianBlur(rng.integers(0, 256, shape, dtype=np.uint8), (0, 0), 1.5)
        for radius in (0.05, 0.2, 0.6, 0.99):  # 0.99 reaches the kx = w/2 column
            expected = plain_b_fft(image, 320, radius)
            assert blur_metric(image, 320, radius) == pytest.approx(expected, abs=1e-6)


def test_more_blur_scores_higher_up_to_the_quantisation_floor(sample_dir: Path):
    capture = cv2.VideoCapture(str(sample_dir / "synthetic" / "clip.mp4"))
    ok, frame = capture.read()
    capture.release()
    assert ok
    gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    sigmas = (1, 2, 3)
    scores = [blur_metric(gray)] + [blur_metric(cv2.GaussianBlur(gray, (0, 0), s)) for s in sigmas]
    assert scores == sorted(scores) and len(set(scores)) == len(scores)
    assert 0.0 <= scores[0] and scores[-1] <= 1.0
    # Beyond that, on this 320×240 clip (not reduced), the 8-bit rounding noise of the
    # blurred frame, whose flat spectrum counts as detail, outweighs what detail is left:
    # the score falls back, but stays far above the ratio a sharp frame reaches.
    heavy = [blur_metric(cv2.GaussianBlur(gray, (0, 0), s)) for s in (4, 8, 16)]
    assert min(heavy) > SamplerParams().blur_ratio * 1.5 * scores[0]
    # Without the rounding (a float frame), the score rises to 1 and stays there.
    smooth = [blur_metric(cv2.GaussianBlur(gray.astype(np.float32), (0, 0), s)) for s in (2, 4, 8, 16)]
    assert scores[2] < smooth[0] < smooth[1] < min(smooth[2:]) and min(smooth[2:]) > 0.999


def blur_plan(name: str, n: int) -> list[str | None]:
    """Which frames of a stream are replaced, and by which blur: runs of 1–3 blurred
    frames after gaps of 2–11 sharp ones, the same for a sequence on every run."""
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    plan: list[str | None] = [None] * n
    kinds = list(BLURS)
    i = SHARP_START
    while True:
        i += int(rng.integers(2, 12))
        run = int(rng.integers(1, 4))
        if i >= n:
            return plan
        for j in range(i, min(i + run, n)):
            plan[j] = kinds[int(rng.integers(len(kinds)))]
        i += run


@pytest.fixture(scope="module")
def streams(data_root: Path) -> dict[str, list[Row]]:
    """Per sequence, a :data:`Row` per frame."""
    sequences: list[Sequence] = discover(data_root / "otb", "otb") + discover(data_root / "vot", "vot")
    with (data_root / "index.csv").open(newline="") as fh:
        listed = sorted(row["name"] for row in csv.DictReader(fh))
    assert sorted(s.name for s in sequences) == listed, (
        f"the sequences below {data_root} are not those of its index.csv")
    out = {}
    for seq in sequences:
        gate = BlurGate(SamplerParams())
        frames = seq.frames[:FRAMES]
        rows = []
        for path, kind in zip(frames, blur_plan(seq.name, len(frames)), strict=True):
            # Blur commutes with the gray conversion, so the gray frame is blurred (3× faster).
            gray = cv2.cvtColor(read_frame(path), cv2.COLOR_BGR2GRAY)
            sharp = gate.measure(gray)
            played = sharp if kind is None else gate.measure(BLURS[kind](gray))
            reference = gate.reference
            rows.append((kind, sharp, played, reference, gate.admit(played)))
        out[seq.name] = rows
    return out


def table(streams) -> str:
    """Per sequence: frames dropped; the range of sharp frames' B_fft; the highest ratio
    of a sharp frame to the gate's median and the lowest of a blurred one (the gate
    drops above ``blur_ratio``)."""
    lines = [f"{'sequence':20s} {'blurred':>7s} {'dropped':>8s} {'sharp':>6s} {'dropped':>8s}"
             f"  {'sharp B_fft':>11s}  {'sharp/median':>12s}  {'blurred/median':>14s}"]
    for name, rows in streams.items():
        blurred = [r for r in rows if r[0] is not None]
        sharp = [r for r in rows if r[0] is None]
        caught = sum(not r[4] for r in blurred) / len(blurred)
        false = sum(not r[4] for r in sharp) / len(sharp)
        b_sharp = [r[1] for r in sharp]
        sharp_ratio = max(r[2] / r[3] for r in sharp if r[3] is not None)
        blurred_ratio = min(r[2] / r[3] for r in blurred if r[3] is not None)
        lines.append(
            f"{name:20s} {len(blurred):7d} {100 * caught:7.1f}% {len(sharp):6d} {100 * false:7.1f}%"
            f"  {min(b_sharp):.2f}–{max(b_sharp):.2f}  {sharp_ratio:12.2f}  {blurred_ratio:14.2f}"
        )
    blurred = [r for rows in streams.values() for r in rows if r[0] is not None]
    sharp = [r for rows in streams.values() for r in rows if r[0] is None]
    lines.append(
        f"{'all':20s} {len(blurred):7d} {100 * sum(not r[4] for r in blurred) / len(blurred):7.1f}%"
        f" {len(sharp):6d} {100 * sum(not r[4] for r in sharp) / len(sharp):7.1f}%"
    )
    return "\n".join(lines)


def test_the_default_gate_drops_blurred_frames_and_keeps_sharp_ones(streams):
    report = table(streams)
    print("\n" + report)
    blurred = [r for rows in streams.values() for r in rows if r[0] is not None]
    sharp = [r for rows in streams.values() for r in rows if r[0] is None]
    assert len(blurred) > 250 and len(sharp) > 1000
    overall_caught = sum(not r[4] for r in blurred) / len(blurred)
    overall_false = sum(not r[4] for r in sharp) / len(sharp)
    assert overall_caught >= 0.98, report
    assert overall_false <= 0.03, report
    for name, rows in streams.items():
        caught = [not r[4] for r in rows if r[0] is not None]
        false = [not r[4] for r in rows if r[0] is None]
        assert sum(caught) / len(caught) >= 0.90, f"{name}: blurred frames kept\n{report}"
        assert sum(false) / len(false) <= 0.10, f"{name}: sharp frames dropped\n{report}"
    for kind in BLURS:
        of_kind = [not r[4] for r in blurred if r[0] == kind]
        assert len(of_kind) > 50 and sum(of_kind) / len(of_kind) >= 0.95, kind


def test_every_blurred_copy_scores_above_its_sharp_frame(streams):
    for name, rows in streams.items():
        worse = [i for i, (kind, sharp, played, _, _) in enumerate(rows) if kind and played <= sharp]
        assert not worse, f"{name}: frames {worse} score no higher blurred"


def test_no_single_threshold_would_do(streams):
    """Why the gate is relative: the sharp frames of some sequences score higher than
    the blurred frames of others, so any absolute threshold either keeps blur in the
    detailed scenes or drops sharp frames in the plain ones."""
    sharp_max = max(r[1] for rows in streams.values() for r in rows if r[0] is None)
    blurred_min = min(r[2] for rows in streams.values() for r in rows if r[0] is not None)
    assert blurred_min < sharp_max
