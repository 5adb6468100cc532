"""The loop's working resolution: frames resized by ``runtime.input_scale`` on the way in,
boxes and records mapped between the input frame and the working copy.

Detectors, feature points and histograms cost less on fewer pixels, so the loop may work
on a smaller copy of each frame; the user gives and gets boxes in the frame they passed.
Keeping the mapping here leaves the loop one coordinate system to think in.
"""

from __future__ import annotations

import cv2
import numpy as np

from hclt_cli.detectors.base import Frame
from hclt_cli.geometry import Box
from hclt_cli.loop.record import FrameRecord


def working_size(width: int, height: int, factor: float) -> tuple[int, int]:
    """The size of a ``width`` × ``height`` frame's working copy at ``factor``."""
    return max(1, int(round(width * factor))), max(1, int(round(height * factor)))


class InputScale:
    """Maps between the input frame and the loop's working copy, ``factor`` times its size."""

    def __init__(self, factor: float) -> None:
        self.factor = factor

    def frame(self, frame: Frame) -> np.ndarray:
        """The working copy of ``frame`` (``frame`` itself at factor 1)."""
        if self.factor == 1.0:
            return frame
        h, w = frame.shape[:2]
        return cv2.resize(frame, working_size(w, h, self.factor), interpolation=cv2.INTER_AREA)

    def box(self, box: Box) -> Box:
        """``box`` of the input frame in working coordinates."""
        s = self.factor
        return box if s == 1.0 else Box(box.x * s, box.y * s, box.w * s, box.h * s)

    def record(self, record: FrameRecord) -> FrameRecord:
        """A record of the working copy in the input frame's coordinates."""
        return record.scaled(1.0 / self.factor)
