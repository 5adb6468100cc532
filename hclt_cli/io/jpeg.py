"""Each frame's JPEG, encoded once for every output that sends it.

With ``--mcap-images jpeg`` the MCAP log and the live view both carry the camera image as
JPEG, and at 720p the encoding costs more than a cheap tracker step. The two run on threads of their own, so
whichever reaches a frame first encodes it and the other takes the bytes.
"""

from __future__ import annotations

import threading
from collections import OrderedDict

import cv2
import numpy as np

DEFAULT_QUALITY = 80
"""OpenCV's 0–100 JPEG quality: small files, the box and texture still clear."""
KEPT = 32
"""Encoded frames kept for a sink that comes later: more than any sink queues."""


def encode_jpeg(frame: np.ndarray, quality: int = DEFAULT_QUALITY) -> bytes:
    ok, jpeg = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("OpenCV could not JPEG-encode the frame")
    return jpeg.tobytes()


class JpegOnce:
    """Thread-safe: :meth:`encode` of the same frame index returns the same bytes, and
    encodes only once, however many threads ask (a late one waits for the first)."""

    def __init__(self, quality: int = DEFAULT_QUALITY) -> None:
        self.quality = quality
        self._lock = threading.Lock()
        self._entries: OrderedDict[int, _Entry] = OrderedDict()

    def encode(self, frame_index: int, frame: np.ndarray) -> bytes:
        with self._lock:
            entry = self._entries.get(frame_index)
            first = entry is None
            if entry is None:
                entry = self._entries[frame_index] = _Entry()
                while len(self._entries) > KEPT:
                    self._entries.popitem(last=False)
        if first:
            try:
                entry.jpeg = encode_jpeg(frame, self.quality)
            finally:
                entry.done.set()
        entry.done.wait()
        if entry.jpeg is None:  # the first encoder failed; fail the same way here
            return encode_jpeg(frame, self.quality)
        return entry.jpeg


class _Entry:
    def __init__(self) -> None:
        self.done = threading.Event()
        self.jpeg: bytes | None = None
