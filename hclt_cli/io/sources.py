"""Where frames come from: one :class:`Source` interface over files, folders and live input.

:func:`open_source` reads a user's ``spec`` and checks it at once, so that a wrong path,
a file that is not a video, an empty folder or a camera that cannot be opened is a
one-line :class:`~hclt_cli.errors.InputError` before any tracking starts.

* **Files and folders** yield every frame, with the media time ``index / fps`` as
  timestamp: evaluation must see every frame.
* **Live input** (cameras, network streams, GStreamer pipelines) is read by a grabber
  thread that keeps only the newest frame. OpenCV's capture buffers a few frames inside
  the driver or demuxer; a consumer slower than the camera would otherwise be handed
  ever older frames (the well-known camera lag). Timestamps are the source's clock
  (:mod:`hclt_cli.io.clock`) at capture and indices count the frames the device
  delivered, so a gap in the indices is a frame the grabber replaced before anyone took
  it.
* **A live source that stops delivering** is reopened ``reconnect_attempts`` times,
  ``reconnect_delay_s`` apart, and then ends with ``end_reason`` saying so; it never
  raises out of :meth:`Source.frames`, so a dead camera ends a run cleanly.
* :class:`RealtimeReplay` plays a file or folder at its own rate through the same live
  path, which is how the sampler is tested and how ``--realtime`` works.
"""

from __future__ import annotations

import os
import re
import sys
import threading
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Generator, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Self

import cv2
import numpy as np

from hclt_cli.errors import DatasetError, InputError
from hclt_cli.io.clock import SYSTEM_CLOCK, Clock
from hclt_cli.io.images import natural_key, read_frame, to_bgr8
from hclt_cli.io.utf8 import is_utf8, utf8_text
from hclt_cli.params import SamplerParams

FOLDER_SUFFIXES = frozenset({".jpg", ".jpeg", ".png", ".bmp"})
"""Image files an input folder may hold, in any mix."""
FRAME_SUBFOLDERS = ("img", "color")
"""Where benchmark folders keep their frames (OTB ``img/``, VOT ``color/``), so a
sequence folder can be given as it is."""
STREAM_SCHEMES = ("rtsp", "rtsps", "rtmp", "http", "https", "udp", "tcp", "srt")
READ_TIMEOUT_S = 5.0
"""A network stream that delivers nothing for this long counts as stopped (FFMPEG's own
default is 30 s, long enough for a run to look frozen)."""
_URL = re.compile(r"^([a-zA-Z][a-zA-Z0-9+.-]*)://")


@dataclass(frozen=True, slots=True)
class SourceFrame:
    """One frame as a source delivers it.

    ``image`` is BGR uint8 ``H×W×3``. ``index`` is the 0-based position in the source (for
    live input, the count of frames the device delivered before this one). ``timestamp``
    is seconds: media time ``index / fps`` for files and folders, the source's clock at
    capture for live input.
    """

    image: np.ndarray
    index: int
    timestamp: float


END_OF_INPUT = "end of input"
STOPPED = "stopped"


def ended_as_asked(end_reason: str | None) -> bool:
    """Whether a source's ``end_reason`` is a normal end: the whole file or folder was
    read, or the run asked it to stop. Anything else (a stream that died, a file that
    decoded fewer frames than it announced) means the run did not end by choice."""
    return end_reason in (END_OF_INPUT, STOPPED)


TRUNCATION_TOLERANCE = 0.01
"""Share of a video's announced frame count that may be missing before its end counts
as early: containers estimate the count from duration and rate, which can be off by a
frame or two on a file that is whole."""


class Source(ABC):
    """Frames from one input, with what the user should know about it.

    ``counters`` always has ``delivered`` (frames handed out by :meth:`frames`); live
    sources add ``grabbed`` (read from the device), ``overwritten`` (replaced by a newer
    frame before the consumer took them) and ``reconnects``. ``end_reason`` says why
    :meth:`frames` stopped (``None`` while it runs). ``clock`` stamps a live source's
    frames and times its waits (:mod:`hclt_cli.io.clock`); a file keeps media time, and
    its clock is the one a real-time replay of it runs on.
    """

    kind: str
    live: bool
    description: str
    fps: float | None
    frame_count: int | None

    def __init__(self, clock: Clock = SYSTEM_CLOCK) -> None:
        self.clock = clock
        self.counters: dict[str, int] = {"delivered": 0}
        self.end_reason: str | None = None
        self._stop = threading.Event()
        self._started = False

    @abstractmethod
    def frames(self) -> Iterator[SourceFrame]:
        """The frames in order; a source is read once."""

    def stop(self) -> None:
        """Make :meth:`frames` end soon (``end_reason`` "stopped"); safe from any thread,
        e.g. a signal handler."""
        self._stop.set()

    def close(self) -> None:
        """Release the device or file; idempotent. Call it from the consuming thread."""
        self.stop()

    def _start_once(self) -> None:
        if self._started:
            raise RuntimeError(f"{self.description}: frames() can be read only once")
        self._started = True

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# -- files and folders ------------------------------------------------------------------


_TEXT_CODEC = "ansi"
"""The codec FFmpeg gives a text file (``.txt`` and others): it renders the text as
frames, so a ground-truth file passed as the source would be "tracked" without a word."""


def _fourcc(capture: cv2.VideoCapture) -> str:
    code = int(capture.get(cv2.CAP_PROP_FOURCC))
    return code.to_bytes(4, "little").decode("latin-1") if 0 <= code < 2**32 else ""


class VideoFileSource(Source):
    """Every frame of a video file, decoded by OpenCV."""

    kind = "video"
    live = False

    def __init__(self, path: Path, folder_fps: float, clock: Clock = SYSTEM_CLOCK) -> None:
        super().__init__(clock)
        self.path = path
        self._capture = cv2.VideoCapture(str(path))
        if self._capture.isOpened() and _fourcc(self._capture) == _TEXT_CODEC:
            self._capture.release()
            raise InputError(f"{path} is a text file, not a video (a box file goes to --init-from)")
        ok, first = self._capture.read() if self._capture.isOpened() else (False, None)
        if not ok or first is None:
            self._capture.release()
            raise InputError(f"{path} is not a video OpenCV can read (no frame decoded)")
        self._first = to_bgr8(first, path)
        reported = self._capture.get(cv2.CAP_PROP_FPS)
        self.fps = reported if 0 < reported < 1000 else None
        self._media_fps = self.fps or folder_fps
        count = int(self._capture.get(cv2.CAP_PROP_FRAME_COUNT))
        self.frame_count = count if count > 0 else None
        h, w = self._first.shape[:2]
        rate = f"{self.fps:.1f} fps" if self.fps else f"fps unknown, timed at {folder_fps:g}"
        frames = f", {self.frame_count} frames" if self.frame_count else ""
        self.description = f"video {path.name} ({w}x{h}, {rate}{frames})"

    def frames(self) -> Iterator[SourceFrame]:
        self._start_once()
        image: np.ndarray | None = self._first
        index = 0
        try:
            while image is not None:
                if self._stop.is_set():
                    self.end_reason = STOPPED
                    return
                self.counters["delivered"] += 1
                yield SourceFrame(image, index, index / self._media_fps)
                index += 1
                ok, raw = self._capture.read()
                image = to_bgr8(raw, self.path) if ok and raw is not None else None
            self.end_reason = self._early_end(index) or END_OF_INPUT
        finally:
            self._capture.release()

    def _early_end(self, decoded: int) -> str | None:
        """Why a file that stopped decoding after ``decoded`` frames ended early, if it did:
        OpenCV's ``read`` fails the same way at the end of a file and at a corrupt or
        missing part, so the container's own count is the only witness."""
        announced = self.frame_count
        if announced is None or decoded >= announced - max(2, TRUNCATION_TOLERANCE * announced):
            return None
        return (f"input ended early: {decoded} of the {announced} frames {self.path.name} announces "
                "could be decoded (a truncated or corrupt file)")

    def close(self) -> None:
        super().close()
        self._capture.release()


class FolderSource(Source):
    """Every image of a folder in natural order (``2.jpg`` before ``10.png``).

    All images must have the size of the first; this is checked as each one is read, so
    a long folder starts at once, and a mismatch is an ``InputError`` naming the file.
    """

    kind = "folder"
    live = False

    def __init__(self, folder: Path, folder_fps: float, clock: Clock = SYSTEM_CLOCK) -> None:
        super().__init__(clock)
        self.folder = folder
        self.files = _folder_images(folder)
        self.fps = self._rate = folder_fps
        self.frame_count = len(self.files)
        self._first = _read_image(self.files[0])
        h, w = self._first.shape[:2]
        self.description = (
            f"folder {folder} ({len(self.files)} images, {w}x{h}, {folder_fps:g} fps nominal)"
        )

    def frames(self) -> Iterator[SourceFrame]:
        self._start_once()
        shape = self._first.shape
        for index, path in enumerate(self.files):
            if self._stop.is_set():
                self.end_reason = STOPPED
                return
            image = self._first if index == 0 else _read_image(path)
            if image.shape != shape:
                raise InputError(
                    f"{path} is {_size(image)} but the folder's first image "
                    f"({self.files[0].name}) is {_size(self._first)}; all frames must have one size"
                )
            self.counters["delivered"] += 1
            yield SourceFrame(image, index, index / self._rate)
        self.end_reason = END_OF_INPUT


def _folder_images(folder: Path) -> list[Path]:
    """The folder's images, or those of its ``img/`` or ``color/`` subfolder."""
    for candidate in (folder, *(folder / sub for sub in FRAME_SUBFOLDERS)):
        if candidate.is_dir():
            images = [
                p
                for p in candidate.iterdir()
                if p.suffix.lower() in FOLDER_SUFFIXES and not p.name.startswith(".") and p.is_file()
            ]
            if images:
                return sorted(images, key=lambda p: natural_key(p.name))
    kinds = "/".join(s.lstrip(".") for s in sorted(FOLDER_SUFFIXES))
    raise InputError(f"no images ({kinds}) in folder {folder}")


def _read_image(path: Path) -> np.ndarray:
    try:
        return read_frame(path)
    except DatasetError as err:
        raise InputError(str(err)) from None


def _size(image: np.ndarray) -> str:
    return f"{image.shape[1]}x{image.shape[0]}"


# -- live input ---------------------------------------------------------------------------


class LatestFrameSource(Source):
    """A live source: a producer thread publishes frames into a one-frame slot and
    :meth:`frames` takes whatever is newest.

    Subclasses implement :meth:`_produce`, which runs on the thread, calls
    :meth:`_publish` for each frame and returns the end reason. An exception raised there
    (a replayed folder with mixed sizes, or a bug) is re-raised by :meth:`frames`, so it
    reaches the consumer instead of dying with the thread. Under a modelled clock the
    producer waits for the slot to be taken instead of replacing its frame
    (:mod:`hclt_cli.io.clock`).
    """

    live = True

    def __init__(self, clock: Clock = SYSTEM_CLOCK) -> None:
        super().__init__(clock)
        self.counters.update(grabbed=0, overwritten=0, reconnects=0)
        self._slot: deque[SourceFrame] = deque(maxlen=1)
        self._ready = threading.Condition()
        self._finished = False
        self._error: Exception | None = None
        self._thread = threading.Thread(target=self._run, name=f"hclt-{self.kind}", daemon=True)

    @abstractmethod
    def _produce(self) -> str:
        """Publish frames until the input ends or :meth:`stop`; return the end reason."""

    def _publish(self, frame: SourceFrame) -> None:
        with self._ready:
            if self.clock.modelled:
                self._ready.wait_for(lambda: not self._slot or self._stop.is_set())
            self.counters["grabbed"] += 1
            if self._slot:
                self.counters["overwritten"] += 1
            self._slot.append(frame)
            self._ready.notify_all()

    def _run(self) -> None:
        reason = "stopped"
        try:
            reason = self._produce()
        except Exception as err:  # re-raised by frames(), in the consumer's thread
            self._error, reason = err, str(err)
        finally:
            with self._ready:
                self.end_reason = "stopped" if self._stop.is_set() else reason
                self._finished = True
                self._ready.notify_all()

    def frames(self) -> Iterator[SourceFrame]:
        self._start_once()
        self._thread.start()
        while True:
            with self._ready:
                self._ready.wait_for(lambda: self._slot or self._finished or self._stop.is_set())
                if self._stop.is_set() or not self._slot:
                    break
                frame = self._slot.popleft()
                self.counters["delivered"] += 1
                self._ready.notify_all()  # a producer waiting for the slot (modelled clock)
            yield frame
        if self._error is not None:
            raise self._error
        self.end_reason = self.end_reason or "stopped"

    def stop(self) -> None:
        super().stop()
        with self._ready:
            self._ready.notify_all()

    def close(self) -> None:
        self.stop()
        if self._thread.is_alive():
            self._thread.join(timeout=READ_TIMEOUT_S + 1.0)


class CaptureSource(LatestFrameSource):
    """A camera, network stream or GStreamer pipeline read through ``cv2.VideoCapture``.

    ``opener`` returns a fresh capture (possibly not opened); it is called once here and
    again for each reconnection. A first frame is read here, so that a device that opens
    but delivers nothing is an ``InputError`` too; it is not handed on: the caller builds
    its tracker before it streams (about a second), and a frame that old would be the one
    the track starts on. The grabber's first frame is.
    """

    def __init__(
        self,
        kind: str,
        label: str,
        opener: Callable[[], cv2.VideoCapture],
        params: SamplerParams,
        lost: str,
        clock: Clock = SYSTEM_CLOCK,
    ) -> None:
        self.kind = kind
        super().__init__(clock)
        self._opener = opener
        self._params = params
        self._lost = lost
        self._capture = opener()
        if not self._capture.isOpened():
            raise InputError(f"cannot open {label}")
        first = self._grab(self._capture)
        if first is None:
            self._capture.release()
            raise InputError(f"{label} opened but delivered no frame")
        # read from the device, and replaced by a newer frame before anyone read it
        self.counters["grabbed"] += 1
        self.counters["overwritten"] += 1
        self._index = 1
        h, w = first.image.shape[:2]
        # A camera's rate is what its driver negotiated; a stream's is often FFMPEG's
        # guess (25 for any MJPEG-over-HTTP), so streams leave it to the sampler's f_C.
        reported = self._capture.get(cv2.CAP_PROP_FPS) if kind != "stream" else 0.0
        self.fps = reported if 0 < reported < 1000 else None
        self.frame_count = None
        rate = f", {self.fps:g} fps nominal" if self.fps else ""
        self.description = f"{label} ({w}x{h}{rate})"

    def _grab(self, capture: cv2.VideoCapture, index: int = 0) -> SourceFrame | None:
        """Read one frame; the timestamp is taken when the frame arrived (``grab``),
        before it is decoded and converted."""
        if not capture.grab():
            return None
        stamp = self.clock.now()
        ok, image = capture.retrieve()
        if not ok or image is None:
            return None
        return SourceFrame(to_bgr8(image, Path(self.kind)), index, stamp)

    def _produce(self) -> str:
        capture: cv2.VideoCapture | None = self._capture
        failures = 0
        try:
            while not self._stop.is_set():
                frame = self._grab(capture, self._index) if capture is not None else None
                if frame is not None:
                    failures = 0
                    self._index += 1
                    self._publish(frame)
                    continue
                if capture is not None:
                    capture.release()
                    capture = None
                attempts = self._params.reconnect_attempts
                if failures >= attempts:
                    tried = f" after {attempts} reconnection attempts" if attempts else ""
                    return f"{self._lost}{tried}"
                if self.clock.wait(self._stop, self._params.reconnect_delay_s):
                    break
                failures += 1
                self.counters["reconnects"] += 1
                candidate = self._opener()
                if candidate.isOpened():
                    capture = candidate
                else:
                    candidate.release()
            return "stopped"
        finally:
            if capture is not None:
                capture.release()

    def close(self) -> None:
        super().close()
        if not self._thread.is_alive():
            self._capture.release()


class RealtimeReplay(LatestFrameSource):
    """A file or folder released at its own frame rate, as if it were a camera.

    A thread hands each frame out at ``start + frame.timestamp`` on ``clock`` into the
    same newest-frame slot as a camera's grabber, so a consumer slower than the file's
    rate loses frames the way it would live. Frames keep their index in the file and get
    the release time as timestamp.
    """

    def __init__(self, source: Source, clock: Clock = SYSTEM_CLOCK) -> None:
        if source.live:
            raise ValueError(f"{source.description} is live already")
        self.kind = source.kind
        super().__init__(clock)
        self.inner = source
        self.fps = source.fps
        self.frame_count = source.frame_count
        self.description = f"{source.description}, replayed in real time"

    def _produce(self) -> str:
        start: float | None = None
        first = 0.0
        frames = self.inner.frames()
        assert isinstance(frames, Generator)  # every Source.frames is a generator function
        try:
            for frame in frames:
                if start is None:
                    start, first = self.clock.now(), frame.timestamp
                if self.clock.wait(self._stop, start + (frame.timestamp - first) - self.clock.now()):
                    return "stopped"
                self._publish(SourceFrame(frame.image, frame.index, self.clock.now()))
        finally:
            frames.close()
        return self.inner.end_reason or "end of input"

    def close(self) -> None:
        self.inner.stop()
        super().close()
        self.inner.close()


# -- opening a spec -----------------------------------------------------------------------


def open_source(
    spec: str, *, params: SamplerParams = SamplerParams(), folder_fps: float = 30.0,
    clock: Clock = SYSTEM_CLOCK,
) -> Source:
    """The source a user's ``spec`` names, checked (first frame read) and ready to read.

    ``spec`` is, in the order tried: a GStreamer pipeline (contains ``!``), a stream URL
    (``rtsp://``, ``http(s)://``...), a camera index (``0``), a device path
    (``/dev/video0``), an image folder, a video file. ``params`` gives the reconnection
    policy of live sources and ``clock`` their time (:mod:`hclt_cli.io.clock`);
    ``folder_fps`` is the nominal rate of image folders (and of videos whose rate OpenCV
    cannot tell), used for their timestamps.
    """
    text = spec.strip()
    path = Path(text).expanduser()
    if "!" in text and not path.exists():
        return _open_gstreamer(text, params, clock)
    url = _URL.match(text)
    if url:
        scheme = url.group(1).lower()
        if scheme not in STREAM_SCHEMES:
            raise InputError(f"unsupported URL scheme {scheme}:// (use one of {', '.join(STREAM_SCHEMES)})")
        return _open_stream(text, params, clock)
    if text.isdigit():
        return _open_camera(int(text), f"camera {text}", params, clock)
    if text.startswith("/dev/"):
        if not path.exists():
            raise InputError(f"no camera at {text} (no such device)")
        return _open_camera(text, f"camera {text}", params, clock)
    check_names_something(text)
    if path.is_dir():
        return FolderSource(path, folder_fps, clock)
    _check_readable(path)
    _check_utf8(path)
    return VideoFileSource(path, folder_fps, clock)


def check_names_something(spec: str) -> None:
    """An :class:`InputError` at once if ``spec`` is meant as a file or folder (not a
    pipeline, stream, camera or device) and there is none, before a command asks for
    anything else (an init box) or starts anything slow."""
    text = spec.strip()
    if not text:
        raise InputError("SOURCE is empty: give a video, an image folder, a camera index or a stream URL")
    if "!" in text or _URL.match(text) or text.isdigit() or text.startswith("/dev/"):
        return
    if not Path(text).expanduser().exists():
        raise InputError(f"{text}: no such file or directory")


def files_read(spec: str) -> list[tuple[str, Path]]:
    """The files a run from ``spec`` reads, named for a message: the video file, or every
    image of a folder; none for a camera, a stream or a pipeline. A spec that names
    nothing readable gives none (:func:`open_source` says why)."""
    text = spec.strip()
    path = Path(text).expanduser()
    if not path.exists() or _URL.match(text) or text.isdigit():
        return []
    if path.is_dir():
        try:
            return [("an image of the source folder", image) for image in _folder_images(path)]
        except InputError:
            return []
    return [("the source", path)]


def _check_readable(path: Path) -> None:
    """An :class:`InputError` saying why ``path`` cannot be opened (permission denied, an
    I/O error), which OpenCV would only report as "no frame decoded"."""
    try:
        os.close(os.open(path, os.O_RDONLY))
    except OSError as err:
        raise InputError(f"cannot read {path}: {(err.strerror or str(err)).lower()}") from None


def _check_utf8(path: Path) -> None:
    """An :class:`InputError` for a file name that is not valid UTF-8: OpenCV's video
    reader takes the name as UTF-8 text, and crashes the process on such a name (a
    segmentation fault, no message) instead of failing."""
    if not is_utf8(path):
        raise InputError(f"{utf8_text(path)}: the name is not valid UTF-8, and OpenCV cannot open such a video; "
                         "rename it (or the folder it is in)")


def _open_camera(device: int | str, label: str, params: SamplerParams, clock: Clock) -> Source:
    """V4L2 on Linux, where it reads multi-planar devices (RK3588 ISP nodes) too;
    OpenCV's default backend elsewhere."""
    api = cv2.CAP_V4L2 if sys.platform.startswith("linux") else cv2.CAP_ANY
    return CaptureSource(
        "camera", label, lambda: cv2.VideoCapture(device, api), params, "camera disconnected", clock
    )


def _open_stream(url: str, params: SamplerParams, clock: Clock) -> Source:
    timeout_ms = int(READ_TIMEOUT_S * 1000)
    options = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, timeout_ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, timeout_ms]
    return CaptureSource(
        "stream", f"stream {url}", lambda: cv2.VideoCapture(url, cv2.CAP_FFMPEG, options),
        params, "stream ended", clock,
    )


def _open_gstreamer(pipeline: str, params: SamplerParams, clock: Clock) -> Source:
    if not has_gstreamer():
        raise InputError(
            f"this OpenCV ({cv2.__version__}) is built without GStreamer, so pipelines cannot "
            "be opened; use a system OpenCV built with GStreamer (e.g. the board image's "
            "python3-opencv), or give a V4L2 device (/dev/videoN) or a stream URL instead"
        )
    return CaptureSource(
        "gstreamer", "GStreamer pipeline",
        lambda: cv2.VideoCapture(pipeline, cv2.CAP_GSTREAMER), params, "pipeline ended", clock,
    )


def has_gstreamer() -> bool:
    """Whether the installed OpenCV was built with GStreamer (PyPI wheels are not)."""
    return re.search(r"GStreamer:\s*YES", cv2.getBuildInformation()) is not None
