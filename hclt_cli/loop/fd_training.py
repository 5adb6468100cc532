"""The FD's training from the track: which frames teach it, at what rate, and when.

A full re-initialisation on an RD box (rate 1) only matters for the last RD frame before
the FD runs again, so it is deferred until then: when the RD runs on every frame, the FD
is not trained at all. Blending rates must be applied on every RD frame. A bad RD frame
(``Q_inst < θ_bad``: the RD itself did not find the target) teaches the FD nothing:
trained there, the FD learns the background where the target was hidden, finds it again
with full confidence on every following frame, and no doubt ever calls the RD back;
untrained, it keeps the target's template and doubts itself until the target is back.

A deferred re-initialisation keeps a copy of the part of the RD frame the FD will read
(:meth:`~hclt_cli.detectors.base.FastDetector.footprint`), not the frame: a caller may
reuse one buffer for every frame (``cap.read(buffer)``, a camera's ring of buffers), and
the FD would then learn from whatever the buffer holds when it next runs.

Every FD call of a loop step goes through here, so here they are counted for the step's
cost. The FD is passed to each call, not kept: the one to train is the loop's own, which
a profiler may have wrapped since the loop was built.
"""

from __future__ import annotations

import math

import numpy as np

from hclt_cli.detectors.base import Detection, FastDetector
from hclt_cli.geometry import Box
from hclt_cli.loop.switching import Choice
from hclt_cli.params import SwitchingParams


class FDTraining:
    """The deferred re-initialisation of one FD, and its calls in the current step."""

    def __init__(self) -> None:
        self._pending: tuple[np.ndarray, Box] | None = None
        """A deferred re-initialisation from the last RD frame."""
        self._calls = 0

    def reset(self) -> None:
        """A new track: nothing deferred, nothing counted."""
        self._pending, self._calls = None, 0

    def detect(self, fd: FastDetector, frame: np.ndarray, center: tuple[float, float],
               size: tuple[float, float]) -> Detection:
        """An FD detection, a deferred re-initialisation applied first; counted."""
        self._ready(fd)
        self._calls += 1
        return fd.detect(frame, center, size)

    def take_calls(self) -> int:
        """The FD calls since the last time this was asked (the loop asks once per step)."""
        calls, self._calls = self._calls, 0
        return calls

    def learn(self, fd: FastDetector, frame: np.ndarray, box: Box, choice: Choice, q_inst: float,
              params: SwitchingParams, theta_bad: float) -> None:
        """Train on a frame the track followed to ``box``, found by ``choice`` with
        quality ``q_inst``: an RD frame re-initialises (deferred) or blends at
        ``fd_retrain_rate`` unless it was bad; an FD frame blends at
        ``fd_self_update_rate``, or at the FD's own rate in ``fd-only`` mode."""
        if choice is Choice.RD and q_inst < theta_bad:
            return
        if choice is Choice.RD:
            if params.fd_retrain_rate >= 1.0:
                footprint = getattr(fd, "footprint", None)  # an FD of before the protocol had it: the frame
                self._pending = _kept(frame, box, footprint(box)) if footprint else (frame.copy(), box)
            else:
                self._ready(fd)
                fd.update(frame, box, rate=params.fd_retrain_rate)
        elif params.fd_self_update_rate > 0:
            fd.update(frame, box, rate=params.fd_self_update_rate)
        elif params.mode == "fd-only":
            fd.update(frame, box)

    def restart(self, fd: FastDetector, frame: np.ndarray, box: Box) -> None:
        """Tracking resumes at ``box``: the FD re-initialised there at once."""
        self._pending = None
        fd.update(frame, box, rate=1.0)

    def _ready(self, fd: FastDetector) -> None:
        """Apply a deferred re-initialisation before the FD is used (or blended)."""
        if self._pending is not None:
            fd.update(*self._pending, rate=1.0)
            self._pending = None


def _kept(frame: np.ndarray, box: Box, footprint: Box) -> tuple[np.ndarray, Box]:
    """A copy of the part of ``frame`` under ``footprint`` (clipped to the frame, never
    empty), and ``box`` in its pixels. Training on it reads what training on the frame
    would: the part holds every pixel the FD reads, and its edges are the frame's wherever
    the FD's crop reaches past them, so the border it replicates is the same."""
    h, w = frame.shape[:2]
    x0 = min(max(math.floor(footprint.x), 0), w - 1)
    y0 = min(max(math.floor(footprint.y), 0), h - 1)
    x1 = max(min(math.ceil(footprint.x + footprint.w), w), x0 + 1)
    y1 = max(min(math.ceil(footprint.y + footprint.h), h), y0 + 1)
    return frame[y0:y1, x0:x1].copy(), Box(box.x - x0, box.y - y0, box.w, box.h)
