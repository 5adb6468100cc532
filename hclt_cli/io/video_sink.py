"""The annotated video: every processed frame with its overlay, one output frame per
input frame (live input may drop frames the encoder cannot keep up with, and counts them).

The writer opens on the first frame, when the size is known. The codec
(:data:`VIDEO_CODECS`) is H.264 in fragmented MP4 when PyAV is installed
(:mod:`hclt_cli.io.h264`: plays in browsers, survives a killed process), else OpenCV's
MPEG-4 Part 2 in ``.mp4``, which desktop players open but browsers do not; ``.avi`` is
always MJPEG. On close the container is finalised, which is what makes a run interrupted
by Ctrl-C still produce a playable file.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from hclt_cli.errors import OutputError
from hclt_cli.io import h264
from hclt_cli.io.draw import draw_record
from hclt_cli.loop.record import FrameRecord

VIDEO_CODECS = ("auto", "h264", "mp4v")
"""``--video-codec``: ``auto`` is ``h264`` where PyAV provides it, else ``mp4v``."""
SUFFIXES = (".mp4", ".avi")
OPENCV_FOURCC = {".avi": "MJPG"}
"""OpenCV's codec by extension where it is not the chosen one."""


class _Writer(Protocol):
    def write(self, frame: np.ndarray) -> None: ...

    def close(self) -> None: ...


def resolve_codec(codec: str, path: Path) -> str:
    """The codec a run with ``--video-codec codec`` writes to ``path``: ``h264``,
    ``mp4v`` or ``mjpg``; an :class:`OutputError` when H.264 is asked for and missing."""
    if codec not in VIDEO_CODECS:
        raise OutputError(f"--video-codec must be one of {', '.join(VIDEO_CODECS)}, got {codec!r}")
    if path.suffix.lower() == ".avi":
        return "mjpg"
    if codec == "mp4v":
        return "mp4v"
    if h264.available():
        return "h264"
    if codec == "h264":
        raise OutputError("--video-codec h264 needs PyAV with its H.264 encoder: pip install 'hclt[h264]'")
    return "mp4v"


class AnnotatedVideoSink:
    name = "video"

    def __init__(self, path: Path, fps: float, codec: str = "auto") -> None:
        if path.suffix.lower() not in SUFFIXES:
            raise OutputError(f"video output {path}: use one of {', '.join(SUFFIXES)}")
        self.path, self.fps = path, fps if fps and fps > 0 else 30.0
        self.codec = resolve_codec(codec, path)
        self._writer: _Writer | None = None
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

    def _open(self, width: int, height: int) -> _Writer:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise OutputError(f"cannot create {self.path.parent}: {err.strerror}") from None
        if self.codec == "h264":
            return h264.H264Writer(self.path, self.fps, width, height)
        fourcc = cv2.VideoWriter.fourcc(*OPENCV_FOURCC.get(self.path.suffix.lower(), "mp4v"))
        writer = cv2.VideoWriter(str(self.path), fourcc, self.fps, (width, height))
        if not writer.isOpened():
            raise OutputError(f"cannot write video {self.path}")
        return _OpenCvWriter(writer)

    def close(self) -> None:
        if self._writer is not None:
            writer, self._writer = self._writer, None
            writer.close()


class _OpenCvWriter:
    def __init__(self, writer: cv2.VideoWriter) -> None:
        self._writer = writer

    def write(self, frame: np.ndarray) -> None:
        self._writer.write(frame)

    def close(self) -> None:
        self._writer.release()
