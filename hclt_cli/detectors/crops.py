"""The three crop schemes the Siamese RDs were trained with.

A Siamese network only works on crops cut the way its training cut them: the same
context around the target, the same corner rounding, the same colour outside the image.
Each scheme is therefore reproduced as its upstream tracker computes it, with its own
coordinate convention stated per function. They share one primitive,
:func:`padded_window`, which copies only the part of the window that lies inside the
frame and pads the rest, so the cost depends on the crop, never on the frame size.

Frames and crops are ``(H, W, 3)`` ``uint8`` arrays; nothing here converts channels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from hclt_cli.detectors.base import Frame

Fill = tuple[int, int, int]
"""A padding colour, one value per channel in the frame's channel order."""


def mean_colour(frame: Frame) -> Fill:
    """The per-channel mean of ``frame``, rounded: the padding colour SiamFC-style
    trackers take once from the first frame ("avg_chans").

    Upstream assigns the float mean into a ``uint8`` array (truncation) in pysot and
    passes it to ``cv2.copyMakeBorder`` (rounding) in FEAR; the difference is below one
    grey level, so one rounded colour serves both.
    """
    b, g, r, _ = cv2.mean(frame)
    return (round(b), round(g), round(r))


def padded_window(
    frame: Frame, x0: int, y0: int, width: int, height: int, fill: Sequence[int]
) -> np.ndarray:
    """Pixels ``[x0, x0 + width) × [y0, y0 + height)`` of ``frame``; those outside the
    frame take the colour ``fill``. Returns a view of ``frame`` when nothing needs padding."""
    frame_h, frame_w = frame.shape[:2]
    ix0, iy0 = max(x0, 0), max(y0, 0)
    ix1, iy1 = min(x0 + width, frame_w), min(y0 + height, frame_h)
    if ix0 >= ix1 or iy0 >= iy1:
        return np.full((height, width, frame.shape[2]), fill, dtype=frame.dtype)
    inside = frame[iy0:iy1, ix0:ix1]
    top, bottom, left, right = iy0 - y0, y0 + height - iy1, ix0 - x0, x0 + width - ix1
    if not (top or bottom or left or right):
        return inside
    return cv2.copyMakeBorder(
        inside, top, bottom, left, right, cv2.BORDER_CONSTANT, value=tuple(fill)
    )


def _resized(patch: np.ndarray, out_size: int) -> np.ndarray:
    """Bilinear resize to ``out_size``² (``cv2.resize`` default), skipped when the patch
    already has that size, as upstream does."""
    if patch.shape[0] == out_size and patch.shape[1] == out_size:
        return patch
    return cv2.resize(patch, (out_size, out_size), interpolation=cv2.INTER_LINEAR)


def context_side(w: float, h: float, context: float = 0.5) -> float:
    """SiamFC's template side ``s_z = sqrt((w + p)(h + p))`` with ``p = context·(w + h)``:
    the target plus a margin of half its mean side on each axis."""
    pad = context * (w + h)
    return math.sqrt((w + pad) * (h + pad))


def siamfc_crop(
    frame: Frame, center: tuple[float, float], side: int, out_size: int, fill: Sequence[int]
) -> np.ndarray:
    """SiamFC / pysot square crop (NanoTrack, LightTrack).

    The window of ``side`` pixels starts at pixel ``floor(c − (side + 1)/2 + 0.5)`` on
    each axis, exactly as upstream computes it from its ``center_pos`` ``c``; which
    centre convention ``c`` follows is the caller's (NanoTrack passes pysot's
    ``x + (w − 1)/2``, LightTrack its ``x + w/2``, each as its upstream does). Pixels
    outside the frame are ``fill`` (the first frame's mean colour). The window is resized
    to ``out_size``².
    """
    side = max(int(side), 1)
    x0 = math.floor(center[0] - (side + 1) / 2 + 0.5)
    y0 = math.floor(center[1] - (side + 1) / 2 + 0.5)
    return _resized(padded_window(frame, x0, y0, side, side, fill), out_size)


def ostrack_side(w: float, h: float, factor: float) -> int:
    """OSTrack's crop side ``ceil(sqrt(w·h)·factor)`` (at least 1 pixel)."""
    return max(math.ceil(math.sqrt(w * h) * factor), 1)


def ostrack_crop(frame: Frame, center: tuple[float, float], side: int, out_size: int) -> np.ndarray:
    """OSTrack square crop (ViTTrack), black outside the frame.

    ``center`` is continuous (hclt's convention, which OSTrack shares); the window's
    top-left is ``round(c − side/2)``. Upstream also blackens the last frame column/row
    whenever the window reaches the right/bottom border (its pad is one pixel too wide);
    here only pixels truly outside the frame are padded.
    """
    x0 = round(center[0] - side / 2)
    y0 = round(center[1] - side / 2)
    return _resized(padded_window(frame, x0, y0, side, side, (0, 0, 0)), out_size)


def fear_context(
    box: tuple[float, float, float, float], offset: float
) -> tuple[int, int, int, int]:
    """FEAR's crop window for a box ``(x, y, w, h)``: the box grown by ``offset·w`` left
    and right and ``offset·h`` top and bottom, truncated towards zero to integers (as
    upstream's ``astype("int32")``)."""
    x, y, w, h = box
    return (
        int(x - offset * w),
        int(y - offset * h),
        max(int(w * (1 + 2 * offset)), 1),
        max(int(h * (1 + 2 * offset)), 1),
    )


def fear_crop(
    frame: Frame, context: tuple[int, int, int, int], out_size: int, fill: Sequence[int]
) -> np.ndarray:
    """FEAR's anisotropic crop: the window from :func:`fear_context`, padded with
    ``fill`` and stretched to ``out_size``² — the aspect ratio is *not* kept."""
    x0, y0, width, height = context
    return _resized(padded_window(frame, x0, y0, width, height, fill), out_size)
