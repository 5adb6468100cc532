"""H.264 in fragmented MP4 through PyAV: an annotated video that plays anywhere, browsers
included, and survives the process being killed.

OpenCV's own writer can only make MPEG-4 Part 2 in an ``.mp4`` (its wheels have no H.264
encoder), which desktop players open but browsers do not. PyAV's wheels bundle FFmpeg
with libx264, so H.264 is one optional install away (``pip install 'hclt[h264]'``; the
bundled x264 is GPL, which is why it is not a default dependency).

Choices, and why:

* ``preset=ultrafast``: the cheapest x264 preset, which costs no more CPU per frame than
  OpenCV's MPEG-4 Part 2 writer (``benchmarks/pipeline_throughput.py`` compares them),
  because a tracker on a weak board needs its cores for tracking; the files are larger
  than a slower preset would make them.
* **Fragmented MP4** (``empty_moov``, a fragment every :data:`FRAGMENT_S` and at each
  keyframe) with packets flushed as they are written: a plain MP4 is unreadable until its
  index is written at close, so a run killed outright (SIGKILL, power loss) would leave
  nothing; a fragmented one keeps every whole fragment, losing at most the last quarter
  second. A keyframe every :data:`KEYFRAME_S` keeps the file seekable.
* One encoder thread: the sink already has a thread of its own, and x264's frame threads
  would compete with the tracker for the same two to eight cores.
* Frames with an odd width or height are padded by one replicated pixel on the right or
  bottom, since 4:2:0 H.264 needs even sizes.
"""

from __future__ import annotations

from collections.abc import Iterable
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from hclt_cli.errors import OutputError

if TYPE_CHECKING:
    from av.container import OutputContainer
    from av.packet import Packet

ENCODER = "libx264"
PRESET = "ultrafast"
CRF = 23
"""x264's constant-quality factor (its default): visually clean overlays at modest size."""
FRAGMENT_S = 0.25
"""Seconds of video per fragment: the most a killed run loses of what the encoder had."""
KEYFRAME_S = 1.0
"""Seconds between keyframes: how finely a player seeks."""


def available() -> bool:
    """Whether PyAV is installed and its FFmpeg has the H.264 encoder."""
    try:
        import av
    except ImportError:
        return False
    try:
        av.codec.Codec(ENCODER, "w")
    except Exception:  # PyAV's UnknownCodecError (and anything else: not usable here)
        return False
    return True


class H264Writer:
    """Write BGR frames of one size to ``path`` as H.264 in fragmented MP4."""

    def __init__(self, path: Path, fps: float, width: int, height: int) -> None:
        import av

        self.path = path
        self._size = (width + width % 2, height + height % 2)
        rate = Fraction(fps).limit_denominator(1001)
        try:
            container = av.open(str(path), "w", format="mp4", options={
                "movflags": "frag_keyframe+empty_moov+default_base_moof",
                "frag_duration": str(round(FRAGMENT_S * 1e6)), "flush_packets": "1"})
        except OSError as err:
            raise OutputError(f"cannot write video {path}: {err.strerror or err}") from None
        self._container: OutputContainer | None = container
        stream = container.add_stream(ENCODER, rate=rate)
        assert isinstance(stream, av.VideoStream)
        stream.width, stream.height = self._size
        stream.pix_fmt = "yuv420p"
        stream.options = {"preset": PRESET, "crf": str(CRF), "g": str(max(1, round(fps * KEYFRAME_S)))}
        stream.codec_context.thread_count = 1
        self._stream = stream
        self._av = av
        self._pts = 0
        self._failed = False

    def write(self, frame: np.ndarray) -> None:
        width, height = self._size
        if frame.shape[1] != width or frame.shape[0] != height:
            frame = cv2.copyMakeBorder(frame, 0, height - frame.shape[0], 0, width - frame.shape[1],
                                       cv2.BORDER_REPLICATE)
        yuv = np.asarray(cv2.cvtColor(frame, cv2.COLOR_BGR2YUV_I420), dtype=np.uint8)
        picture = self._av.VideoFrame.from_ndarray(yuv, format="yuv420p")
        picture.pts = self._pts
        self._pts += 1
        self._mux(self._stream.encode(picture))

    def _mux(self, packets: Iterable[Packet]) -> None:
        assert self._container is not None, "writer is closed"
        if self._failed:
            raise OutputError(f"cannot write video {self.path}: an earlier write failed")
        try:
            self._container.mux(list(packets))
        except OSError as err:
            self._failed = True  # FFmpeg's muxer must not be used again: it crashes the process
            raise OutputError(f"cannot write video {self.path}: {err.strerror or err}") from None

    def close(self) -> None:
        """Flush the encoder and finish the file; idempotent. After a failed write the
        muxer is left alone (FFmpeg crashes when a failed muxer is flushed or closed);
        what was written before the failure stays readable."""
        container = self._container
        if container is None:
            return
        try:
            if not self._failed:
                self._mux(self._stream.encode(None))
        finally:
            self._container = None
            if not self._failed:
                container.close()
