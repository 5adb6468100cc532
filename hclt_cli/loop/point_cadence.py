"""When the feature points run, and what holds between their runs.

The points run once ``interval`` frames have passed since they last ran (every frame at
1), on RD and FD frames alike. Between runs their retention terms ``(r_f, Δr_f)`` hold,
and when they run again LK is seeded with the motion predicted since the box reported
on the frame they last ran: the target has moved on by several frames' worth.

The points are passed to each call, not kept: the ones to run are the loop's own, which a
profiler may have wrapped since the loop was built.
"""

from __future__ import annotations

import numpy as np

from hclt_cli.geometry import Box
from hclt_cli.loop.feedforward import FeaturePoints, PointFlow, Retention
from hclt_cli.params import FeedforwardParams


class PointCadence:
    """The frame the points last ran on, its retention terms and its reported box."""

    def __init__(self) -> None:
        self._frame = 0
        self.retention = (1.0, 0.0)
        """``(r_f, Δr_f)`` of the last frame the points ran on (neutral until they run)."""
        self._box: Box | None = None

    def reset(self, points: FeaturePoints, frame: np.ndarray, box: Box, index: int) -> None:
        """Fresh points on ``box`` in frame ``index``, with neutral retention terms."""
        points.reset(frame, box)
        self._frame, self.retention, self._box = index, (1.0, 0.0), box

    def follow(self, points: FeaturePoints, frame: np.ndarray, index: int, center: tuple[float, float],
               params: FeedforwardParams) -> PointFlow | None:
        """Where the points went in frame ``index``, searching around the motion to
        ``center``; None when they are not due."""
        if not (params.use_feedforward and index - self._frame >= params.interval):
            return None
        assert self._box is not None, "reset() first"
        return points.follow(frame, (center[0] - self._box.cx, center[1] - self._box.cy))

    def settle(self, points: FeaturePoints, frame: np.ndarray, box: Box, flow: PointFlow, index: int) -> Retention:
        """The points' retention in ``box``, which holds from frame ``index`` on."""
        retention = points.settle(frame, box, flow)
        self._frame, self.retention = index, (retention.r_f, retention.delta_rf)
        return retention

    def reported(self, box: Box) -> None:
        """The box reported on the frame the points ran on."""
        self._box = box
