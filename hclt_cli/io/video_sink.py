"""The annotated video: every processed frame with its overlay, one output frame per
input frame.

The writer opens on the first frame (when the size is known). The container follows the
file extension: ``.mp4`` is MPEG-4 Part 2 (``mp4v``, plays in browsers' and desktop
players' software decoders and needs no licence-encumbered encoder), ``.avi`` is MJPEG.
On close the container is finalised, which is what makes a run interrupted by Ctrl-C
still produce a playable file.
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np

from hclt_cli.errors import OutputError
from hclt_cli.io.draw import draw_record
from hclt_cli.loop.record import FrameRecord

FOURCC = {".mp4": "mp4v", ".avi": "MJPG", ".mkv": "mp4v"}


class AnnotatedVideoSink:
    name = "video"

    def __init__(self, path: Path, fps: float) -> None:
        if path.suffix.lower() not in FOURCC:
            raise OutputError(f"video output {path}: use one of {', '.join(FOURCC)}")
        self.path, self.fps = path, fps if fps and fps > 0 else 30.0
        self._writer: cv2.VideoWriter | None = None
        self.frames = 0
        self.last_draw_s = 0.0
        """How long the last :meth:`write` spent drawing the overlay; the rest of it was
        encoding and writing. ``hclt profile`` reports the two apart: drawing is the
        overlay's cost, encoding the container's."""

    def write(self, frame: np.ndarray, record: FrameRecord) -> None:
        if self._writer is None:
            self._writer = self._open(frame.shape[1], frame.shape[0])
        t0 = time.perf_counter()
        annotated = draw_record(frame, record)
        self.last_draw_s = time.perf_counter() - t0
        self._writer.write(annotated)
        self.frames += 1

    def _open(self, width: int, height: int) -> cv2.VideoWriter:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise OutputError(f"cannot create {self.path.parent}: {err.strerror}") from None
        fourcc = cv2.VideoWriter.fourcc(*FOURCC[self.path.suffix.lower()])
        writer = cv2.VideoWriter(str(self.path), fourcc, self.fps, (width, height))
        if not writer.isOpened():
            raise OutputError(f"cannot write video {self.path}")
        return writer

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None
