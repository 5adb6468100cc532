"""The FFT blur metric ``B_fft`` of Stage 1 (paper §3.1).

The paper says only that each sampled frame "undergoes a Fast Fourier Transform to compute
a blur metric B_fft" and that frames above a threshold are dropped; the metric itself is
left open. The one used here is the share of spectral magnitude that lies *inside* a
low-frequency disc:

    B_fft = 1 − E_out / E_total = E_in / E_total

on the gray frame reduced by a power of two until its longer side is at most ``size``,
Hann-windowed, with the DC term left out. Blur is a low-pass filter, so it moves the
balance towards the disc and ``B_fft`` rises towards 1; a uniform frame (no detail at
all) is 1 by definition.

**How it is used.** The metric depends on the scene as much as on the blur: a sharp view
of sea and sky scores above a blurred street, so no one threshold separates sharp from
blurred across scenes (one per sequence nearly always would). Within a stream the scene
changes slowly and blur is a jump, so the sampler judges each frame against the median of
the stream's recent sharp frames (:class:`~hclt_cli.io.sampler.BlurGate`,
``blur_ratio``). ``tests/test_blur.py`` holds the gate to that on real sequences with
blurred copies mixed in (``-s`` prints the table); ``docs/design-choices.md`` (Sampler)
has the measurements behind each choice below.

* **Magnitude, not power.** Natural images have most of their power in the lowest few
  frequencies, so a power ratio sits near 1 for any frame and squeezes sharp and
  blurred together.
* **A Hann window before the FFT.** The FFT treats the frame as periodic, so the jump
  between its left and right (top and bottom) edges shows up as high-frequency energy
  that no blur removes; the window takes that step away.
* **Downscale by powers of two, keeping the aspect ratio.** A factor-4 step takes the
  mean of the middle 2 × 2 pixels of each 4 × 4 block, a factor-2 step that of each
  2 × 2 block. The one pass over the full frame is most of the metric's cost, and the
  factor-4 step reads only half its rows. It also folds part of the finest detail into
  the measured band instead of averaging it away (aliasing); blur removes that detail
  first, so the folding does not make blurred frames look sharp, and the 2 × 2 mean
  still halves the noise of a single pixel. Keeping the aspect ratio keeps pixels
  square, so the disc is a disc in the scene too. The reduced frame is cropped (centred,
  a few pixels at most) to even sides whose only prime factors are 2, 3 and 5, the sizes
  the FFT is fast at.
* **Half the spectrum.** A real frame's spectrum is its own mirror image, so the FFT's
  packed output (half the bins) is read instead of the full complex one; it is cheaper
  to compute and to take magnitudes of, and gives the same value.
* **``size`` 320.** It sets how fine a blur can still be seen: a 720p frame is reduced
  4 times, to 320 × 180, where 3 px of blur is still 0.75 px. A smaller size misses
  fine blur; a larger one costs more and, as sharp frames then score nearer 1, leaves
  the ratio less room.
* **``radius`` 0.2** (of the half-spectrum) leaves the widest range of ``blur_ratio``
  that drops every blurred copy: a smaller disc counts coarse structure, which varies
  with the scene, as detail and drops more sharp frames; a larger one counts only the
  finest detail and misses mild blur.
* **Relative to the frame, not the pixel.** Blur is measured on the downscaled frame, so
  a blur of a few pixels on a 1280-px frame weighs less than the same blur on a 320-px
  frame: what harms tracking is blur relative to the target, and targets scale with the
  frame.

Limits: less detail reads as blur, so a plain object that fills much of the view (an
occluder passing close to the camera, a zoom onto a plain surface) scores like a blurred
frame and is dropped until the sampler adopts the new view. And noise reads as detail,
as its spectrum is flat: in a dim, noisy scene some blurred frames pass the ratio, most
of all where the scene itself is plain (sea and sky); and the 8-bit rounding of a
heavily blurred frame that is not reduced pulls its ``B_fft`` back down a little, though
it stays far above any sharp frame's.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np


def blur_metric(image: np.ndarray, size: int = 320, radius: float = 0.2) -> float:
    """``B_fft`` of a BGR or gray frame, in [0, 1]; larger is blurrier.

    ``size`` bounds the longer side of the reduced frame the FFT runs on (a frame already
    that small is used as it is). ``radius`` is the low-frequency disc's radius as a
    fraction of the half-spectrum (``radius / 2`` cycles per pixel of the reduced frame);
    energy outside it counts as detail.
    """
    small = _downscale(image, size)
    low, high = cv2.minMaxLoc(small)[:2]
    if low == high:
        return 1.0  # no detail at all
    h, w = small.shape
    window = _window(h, w)
    # (frame − mean) · window, in two passes over the small frame
    windowed = cv2.multiply(small, window, dtype=cv2.CV_32F)
    windowed = cv2.scaleAdd(window, -cv2.mean(small)[0], windowed)
    packed = cv2.dft(windowed)
    inner, first, last = _magnitudes(packed)
    w_inner, w_first, w_last = _weights(h, w, radius)
    total = float(np.vdot(inner, w_inner[1])) + float(first @ w_first[1]) + float(last @ w_last[1])
    inside = float(np.vdot(inner, w_inner[0])) + float(first @ w_first[0]) + float(last @ w_last[0])
    return inside / total


def _downscale(image: np.ndarray, size: int) -> np.ndarray:
    """Gray, reduced by a power of two until the longer side is at most ``size`` (or
    the shorter below 16: a strip is not reduced away), then cropped at the centre to
    FFT-friendly sides.

    Each factor of 4 takes the mean of the middle 2 × 2 pixels of every 4 × 4 block
    (``INTER_LINEAR`` at exactly ¼ is that), a last factor of 2 the mean of every 2 × 2
    block (``INTER_AREA``). The factor-4 step reads only half the rows, and on a 720p
    frame the one pass over the full frame is most of the metric's cost. Blocks that do
    not fit at the edges are left out. A colour frame is converted to gray after the
    first step, on a fraction of its pixels: both are linear, so the order changes
    nothing but the rounding."""
    if size < 8:
        raise ValueError(f"blur size must be at least 8, got {size}")
    if min(image.shape[:2]) < 4:
        h, w = image.shape[:2]
        raise ValueError(f"a {w}×{h} frame is too small for the blur metric")
    while max(image.shape[:2]) > size and min(image.shape[:2]) >= 16:
        h, w = image.shape[:2]
        quarter = max(h, w) > 2 * size and min(h, w) >= 32
        # INTER_LINEAR at exactly 1/4 is the mean of the middle 2 × 2 of each 4 × 4 block.
        k, interpolation = (4, cv2.INTER_LINEAR) if quarter else (2, cv2.INTER_AREA)
        blocks = image[: h - h % k, : w - w % k]
        image = cv2.resize(blocks, (w // k, h // k), interpolation=interpolation)
        if image.ndim == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    h, w = gray.shape
    fh, fw = _fft_side(h), _fft_side(w)
    top, left = (h - fh) // 2, (w - fw) // 2
    return gray[top : top + fh, left : left + fw]


@lru_cache(maxsize=64)
def _fft_side(n: int) -> int:
    """The largest even ``m ≤ n`` whose only prime factors are 2, 3 and 5 (even, so that
    the packed spectrum has the one layout :func:`_magnitudes` reads)."""
    for m in range(n - n % 2, 1, -2):
        k = m
        for p in (2, 3, 5):
            while k % p == 0:
                k //= p
        if k == 1:
            return m
    raise ValueError(f"no FFT side fits in {n}")


def _magnitudes(packed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Spectral magnitudes from ``cv2.dft``'s packed (CCS) output of a real frame of even
    sides, which holds half the spectrum (the other half is its mirror image) and costs
    less than the full complex one. Columns 1 … w−2 hold the complex bins of ``kx = 1 …
    w/2−1`` for every ``ky``; column 0 (``kx = 0``) and column w−1 (``kx = w/2``) each hold
    a 1-D packed spectrum along y: the real ``ky = 0``, then (re, im) pairs of ``ky = 1
    … h/2−1``, then the real ``ky = h/2``. Returns (inner bins, column-0 bins, last-column
    bins), the latter two for ``ky = 0 … h/2``."""
    h, w = packed.shape
    inner = np.abs(packed[:, 1 : w - 1].view(np.complex64))
    edges = []
    for column in (packed[:, 0], packed[:, w - 1]):
        pairs = np.hypot(column[1 : h - 1 : 2], column[2 : h - 1 : 2])
        edges.append(np.concatenate(([abs(column[0])], pairs, [abs(column[h - 1])])))
    return inner, edges[0], edges[1]


@lru_cache(maxsize=8)
def _window(h: int, w: int) -> np.ndarray:
    """2-D Hann window (periodic: ``0.5 − 0.5·cos(2πn/N)``), cached per shape (the
    sampler calls this for every frame)."""
    wy = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(h) / h)
    wx = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(w) / w)
    return np.outer(wy, wx).astype(np.float32)


@lru_cache(maxsize=8)
def _weights(h: int, w: int, radius: float) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """(inside-the-disc, everywhere) weights for each of the three parts of
    :func:`_magnitudes`. A bin that stands for itself and its mirror image counts twice;
    the DC term (``kx = ky = 0``, what is left of the mean) counts for neither.
    Frequencies are cycles per pixel, so the disc is round in the scene whatever the
    frame's aspect ratio."""
    fy, fx = np.fft.fftfreq(h), np.fft.fftfreq(w)
    disc = np.hypot(fy[:, None], fx[None, 1 : w // 2]) <= radius / 2
    inner = (2.0 * disc, np.full(disc.shape, 2.0))
    k = np.arange(h // 2 + 1)
    ky = np.abs(fy[k])  # ky = h/2 is −0.5 in fftfreq
    mirrored = np.where((k == 0) | (k == h // 2), 1.0, 2.0)
    first = (mirrored * ((k > 0) & (ky <= radius / 2)), mirrored * (k > 0))
    last = (mirrored * (np.hypot(ky, 0.5) <= radius / 2), mirrored)
    return tuple((np.asarray(on, np.float32), np.asarray(every, np.float32)) for on, every in (inner, first, last))
