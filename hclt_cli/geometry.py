"""Axis-aligned boxes in continuous pixel coordinates.

Convention (used everywhere in hclt, documented in docs/conventions.md): a box is
``(x, y, w, h)`` with ``(x, y)`` its top-left corner; its centre is ``(x + w/2, y + h/2)``
and IoU is computed on continuous areas (no OTB "+1"). Boxes are floats: integer boxes
(OpenCV's ``Rect``) lose sub-pixel motion that the observer and the metrics need.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Box:
    """A box ``(x, y, w, h)``: top-left corner plus size, in pixels."""

    x: float
    y: float
    w: float
    h: float

    @classmethod
    def from_center(cls, cx: float, cy: float, w: float, h: float) -> Box:
        return cls(cx - w / 2.0, cy - h / 2.0, w, h)

    @classmethod
    def from_xyxy(cls, x1: float, y1: float, x2: float, y2: float) -> Box:
        return cls(x1, y1, x2 - x1, y2 - y1)

    @property
    def cx(self) -> float:
        return self.x + self.w / 2.0

    @property
    def cy(self) -> float:
        return self.y + self.h / 2.0

    @property
    def center(self) -> tuple[float, float]:
        return (self.cx, self.cy)

    @property
    def size(self) -> tuple[float, float]:
        return (self.w, self.h)

    @property
    def diag(self) -> float:
        """The box diagonal ``d = sqrt(w² + h²)``: the observer's scale state."""
        return math.hypot(self.w, self.h)

    @property
    def area(self) -> float:
        return max(self.w, 0.0) * max(self.h, 0.0)

    def xyxy(self) -> tuple[float, float, float, float]:
        return (self.x, self.y, self.x + self.w, self.y + self.h)

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.x, self.y, self.w, self.h))

    def with_center(self, cx: float, cy: float) -> Box:
        return Box.from_center(cx, cy, self.w, self.h)

    def with_size(self, w: float, h: float) -> Box:
        """Same centre, new size."""
        return Box.from_center(self.cx, self.cy, w, h)

    def with_diag(self, d: float) -> Box:
        """Same centre and aspect ratio, diagonal ``d``."""
        k = d / self.diag if self.diag > 0 else 1.0
        return self.with_size(self.w * k, self.h * k)

    def iou(self, other: Box) -> float:
        return iou(self, other)

    def clipped(self, width: int, height: int) -> Box:
        """The part of the box inside a ``width``×``height`` image (may be empty)."""
        x1, y1, x2, y2 = self.xyxy()
        x1, x2 = min(max(x1, 0.0), width), min(max(x2, 0.0), width)
        y1, y2 = min(max(y1, 0.0), height), min(max(y2, 0.0), height)
        return Box.from_xyxy(x1, y1, x2, y2)

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.x, self.y, self.w, self.h)


def iou(a: Box, b: Box) -> float:
    """Intersection over union on continuous areas; 0 when either box is empty."""
    ax1, ay1, ax2, ay2 = a.xyxy()
    bx1, by1, bx2, by2 = b.xyxy()
    iw = min(ax2, bx2) - max(ax1, bx1)
    ih = min(ay2, by2) - max(ay1, by1)
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    union = a.area + b.area - inter
    return inter / union if union > 0 else 0.0


def parse_box(text: str) -> Box:
    """Parse ``"x,y,w,h"`` (commas, tabs or spaces) into a Box; raises ValueError."""
    return box_from_values(text.replace(",", " ").replace("\t", " ").split(), repr(text))


def box_from_values(values: Iterable[str | float], shown: str) -> Box:
    """Four finite numbers ``x, y, w, h`` as a Box; raises ValueError naming ``shown``
    (how the user gave them)."""
    try:
        numbers = [float(v) for v in values]
    except (TypeError, ValueError):
        raise ValueError(f"expected 4 numbers x,y,w,h, got {shown}") from None
    if len(numbers) != 4:
        raise ValueError(f"expected 4 numbers x,y,w,h, got {shown}")
    if not all(math.isfinite(v) for v in numbers):
        raise ValueError(f"every value must be a finite number, got {shown}")
    return Box(*numbers)
