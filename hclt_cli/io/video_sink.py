"""The annotated video: every processed frame with its overlay, drawn once, encoded once,
for the MP4 and for whoever else carries the stream (the MCAP log and the live view, as
``foxglove.CompressedVideo``). Live input may drop frames the encoder cannot keep up
with, and counts them.

The writer opens on the first frame, when the size is known. The codec
(:data:`VIDEO_CODECS`) is H.264 in fragmented MP4 when PyAV is installed
(:mod:`hclt_cli.io.h264`: plays in browsers, survives a killed process), else OpenCV's
MPEG-4 Part 2 in ``.mp4``, which desktop players open but browsers do not; ``.avi`` is
always MJPEG. The H.264 access units go to every :class:`VideoConsumer`: with an H.264 MP4
they are the MP4's own; with another codec, or no MP4 at all (``--no-video``), the sink
runs an H.264 encoder for the consumers alone. On close the container is finalised,
which is what makes a run interrupted by Ctrl-C still produce a playable file.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np

from hclt_cli.errors import OutputError
from hclt_cli.io import h264
from hclt_cli.io.draw import draw_record, draw_targets
from hclt_cli.io.h264 import AccessUnit, EncoderSettings
from hclt_cli.io.mcap_log import record_seconds
from hclt_cli.io.sink_thread import SinkThread
from hclt_cli.loop.record import FrameRecord
from hclt_cli.loop.targets import FrameTargets

VIDEO_CODECS = ("auto", "h264", "mp4v")
"""``--video-codec``: ``auto`` is ``h264`` where PyAV provides it, else ``mp4v``."""
SUFFIXES = (".mp4", ".avi")
OPENCV_FOURCC = {".avi": "MJPG"}
"""OpenCV's codec by extension where it is not the chosen one."""


class VideoConsumer(Protocol):
    """An output that carries the H.264 stream (the MCAP log, the live view)."""

    def wants_video(self) -> bool:
        """Whether it takes access units now (a live view with nobody watching does not)."""
        ...

    def write_video(self, unit: AccessUnit) -> None: ...


class VideoOnThread:
    """A consumer whose access units are written on its own sink's thread
    (:meth:`~hclt_cli.io.sink_thread.SinkThread.call`), not on the encoder's: the MCAP
    log's JSON, base64 and chunk writes then leave the encoder's thread, the slowest of a
    run with every output on, to a thread that waits most of the time."""

    def __init__(self, consumer: VideoConsumer, thread: SinkThread) -> None:
        self.consumer, self._thread = consumer, thread

    def wants_video(self) -> bool:
        return self.consumer.wants_video()

    def write_video(self, unit: AccessUnit) -> None:
        consumer = self.consumer
        self._thread.call(lambda: consumer.write_video(unit))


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
    """The annotated frames to ``path`` (None: no file, the H.264 stream for the
    consumers only, and the sink is named ``h264``) and to every consumer added to
    :attr:`consumers`.

    ``encode_thread`` puts the H.264 encoder on a thread of its own behind this sink
    (:class:`H264Stage` in a :class:`~hclt_cli.io.sink_thread.SinkThread`; ``drop_frames``
    is its policy when x264 falls behind): the drawing and the colour conversion then run on
    the caller's thread and x264 on the other, so a threaded run's video costs the slowest
    of the two, not their sum. Without it the encoder runs inline (``hclt profile`` times
    drawing and encoding apart on one thread)."""

    def __init__(self, path: Path | None, fps: float, codec: str = "auto",
                 settings: EncoderSettings | None = None, max_fps: float | None = None,
                 encode_thread: bool = False, drop_frames: bool = False) -> None:
        if path is not None and path.suffix.lower() not in SUFFIXES:
            raise OutputError(f"video output {path}: use one of {', '.join(SUFFIXES)}")
        self.path, self.fps = path, fps if fps and fps > 0 else 30.0
        self.name = "video" if path is not None else "h264"
        self.codec = resolve_codec(codec, path) if path is not None else "h264"
        self.settings = settings or EncoderSettings()
        self.consumers: list[VideoConsumer] = []
        self._writer: _Writer | None = None
        self._encoder: h264.H264Encoder | None = None
        self._stage: H264Stage | None = None
        self._stage_sink: H264Stage | SinkThread | None = None
        """Where pictures go: the stage itself, or the thread in front of it."""
        self._encode_thread, self._drop_frames = encode_thread, drop_frames
        self._opened = False
        self.max_fps = max_fps
        """Frames encoded per second of wall time at most, for a stream with no file behind it
        that only a live view watches: a file tracked several times faster than a camera
        would otherwise cost an encode per frame for a viewer who sees a fraction of them."""
        self._next_s = 0.0
        self.frames = 0
        self.last_draw_s = 0.0
        """How long the last :meth:`write` spent drawing the overlay; the rest of it was
        encoding and writing. ``hclt profile`` reports the two apart: drawing is the
        overlay's cost, encoding the container's."""

    def write(self, frame: np.ndarray, record: FrameRecord) -> None:
        wanting = any(consumer.wants_video() for consumer in self.consumers)
        if self.path is None and not wanting:
            if self._stage is not None:  # nothing to write: a viewer who comes later starts at a keyframe
                self._stage.request_keyframe(record_seconds(record))
            return
        if self.path is None and self.max_fps:
            now = time.monotonic()
            if now < self._next_s:
                return
            self._next_s = now + 1.0 / self.max_fps
        if not self._opened:
            self._open(frame.shape[1], frame.shape[0])
        t0 = time.perf_counter()
        annotated = self._annotate(frame, record)
        self.last_draw_s = time.perf_counter() - t0
        if self._writer is not None:
            self._writer.write(annotated)
        if self._stage is not None and self._stage_sink is not None:
            if wanting or self._stage.path is not None:
                self._stage_sink.write(self._stage.picture(annotated), record)
            else:  # the MP4 is OpenCV's and nobody watches: a viewer who comes later starts at a keyframe
                self._stage.request_keyframe(record_seconds(record))
        self.frames += 1

    def _annotate(self, frame: np.ndarray, record: FrameRecord) -> np.ndarray:
        return draw_record(frame, record)

    def _open(self, width: int, height: int) -> None:
        if self.path is not None:
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as err:
                raise OutputError(f"cannot create {self.path.parent}: {err.strerror}") from None
        if self.path is not None and self.codec == "h264":
            self._encoder = h264.H264Encoder(self.fps, width, height, self.settings, self.path)
        else:
            if self.path is not None:
                self._writer = self._open_opencv(self.path, width, height)
            if self.consumers:
                self._encoder = h264.H264Encoder(self.fps, width, height, self.settings)
        if self._encoder is not None:
            self._stage = H264Stage(self._encoder, self.consumers)
            self._stage_sink = (SinkThread(self._stage, drop_frames=self._drop_frames) if self._encode_thread
                                else self._stage)
        self._opened = True

    def _open_opencv(self, path: Path, width: int, height: int) -> _Writer:
        fourcc = cv2.VideoWriter.fourcc(*OPENCV_FOURCC.get(path.suffix.lower(), "mp4v"))
        writer = cv2.VideoWriter(str(path), fourcc, self.fps, (width, height))
        if not writer.isOpened():
            raise OutputError(f"cannot write video {path}")
        return _OpenCvWriter(writer)

    def report(self) -> dict[str, Any]:
        """The encoder thread's counters (:meth:`SinkThread.report`), when it has one, and
        the images it dropped (live input), which are frames the video does not have."""
        if not isinstance(self._stage_sink, SinkThread):
            return {}
        encoder = self._stage_sink.report()
        return {"encoder": encoder, "images_dropped": encoder["images_dropped"]}

    def close(self) -> None:
        """Encode what is queued, flush the encoder and finish the files."""
        writer, self._writer = self._writer, None
        try:
            if self._stage_sink is not None:  # closing twice is a no-op; its report stays
                self._stage_sink.close()
        finally:
            if writer is not None:
                writer.close()


class H264Stage:
    """The encoding half of the annotated video: I420 pictures in
    (:meth:`~hclt_cli.io.h264.H264Encoder.picture`), access units out to the encoder's MP4
    and to every consumer; a :class:`~hclt_cli.io.sink.Sink` of pictures, so that a
    :class:`~hclt_cli.io.sink_thread.SinkThread` can run it. A consumer that starts
    wanting the stream asks for a keyframe from the drawing thread
    (:meth:`request_keyframe`) with the time of the frame it skipped: the first picture
    of that time or later is the keyframe, not one that was queued before the request."""

    frame_use = "required"

    def __init__(self, encoder: h264.H264Encoder, consumers: list[VideoConsumer]) -> None:
        self.name = "h264 encode"
        self.path = encoder.path
        self.picture = encoder.picture
        """The I420 picture of a BGR frame, made on the caller's thread."""
        self._encoder = encoder
        self._consumers = consumers
        self._key_from: float | None = None
        """A keyframe is due at the first picture of this time or later."""
        self._key_lock = threading.Lock()

    def request_keyframe(self, from_seconds: float) -> None:
        with self._key_lock:
            self._key_from = from_seconds if self._key_from is None else max(self._key_from, from_seconds)

    def write(self, frame: np.ndarray, record: FrameRecord | FrameTargets) -> None:
        seconds = record_seconds(record)
        with self._key_lock:
            keyframe = self._key_from is not None and seconds >= self._key_from
            if keyframe:
                self._key_from = None
        self._hand_out(self._encoder.encode_picture(frame, seconds, keyframe=keyframe))

    def _hand_out(self, units: list[AccessUnit]) -> None:
        for unit in units:
            for consumer in self._consumers:
                consumer.write_video(unit)

    def close(self) -> None:
        self._hand_out(self._encoder.close())


class TargetsVideoSink(AnnotatedVideoSink):
    """The annotated video of a run with several targets, each drawn in its own colour
    with its number (:func:`~hclt_cli.io.draw.draw_targets`); takes
    :class:`~hclt_cli.loop.targets.FrameTargets`. As for one target, each frame is drawn
    and encoded once, for the MP4 and for the consumers of the H.264 stream."""

    def _annotate(self, frame: np.ndarray, record: FrameRecord | FrameTargets) -> np.ndarray:
        records = record.records if isinstance(record, FrameTargets) else (record,)
        return draw_targets(frame, records)


class _OpenCvWriter:
    def __init__(self, writer: cv2.VideoWriter) -> None:
        self._writer = writer

    def write(self, frame: np.ndarray) -> None:
        self._writer.write(frame)

    def close(self) -> None:
        self._writer.release()
