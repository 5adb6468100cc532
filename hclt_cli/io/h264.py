"""One H.264 encode through PyAV: the annotated video (fragmented MP4, plays anywhere,
browsers included, and survives the process being killed) and the Annex B access units
that the MCAP log and the live view carry as ``foxglove.CompressedVideo``, from the same
encoder.

OpenCV's own writer can only make MPEG-4 Part 2 in an ``.mp4`` (its wheels have no H.264
encoder), which desktop players open but browsers do not. PyAV's wheels bundle FFmpeg
with libx264, so H.264 is one optional install away (``pip install 'hclt[h264]'``; the
bundled x264 is GPL, which is why it is not a default dependency).

Choices, and why:

* ``preset=ultrafast`` for files and live input alike: the outputs share the cores with
  the tracker, and every slower preset costs about twice the CPU per frame or more for
  files a sixth smaller (``benchmarks/README.md`` has the table). Live input adds
  ``tune=zerolatency``: no frame is held back in x264's lookahead or frame threads, so a
  viewer sees each frame as soon as it is tracked (threads split a frame into slices).
* No B-frames: Foxglove cannot play a stream with them, and a player does not need them.
* A keyframe at least every :data:`KEYFRAME_S` of the frames' own time (forced by
  timestamp, so a live run that drops frames keeps the spacing): a player seeks to it, a
  viewer that joins starts there, and the MCAP log starts a chunk with each, so any chunk
  decodes on its own. At ``ultrafast`` a keyframe every half second costs about 2 % more
  bytes than one a second.
* Encoder threads: :func:`encoder_threads`, the cores the tracker and the decoder leave.
* **Fragmented MP4** (``empty_moov``, a fragment every :data:`FRAGMENT_S` and at each
  keyframe) with packets flushed as they are written: a plain MP4 is unreadable until its
  index is written at close, so a run killed outright (SIGKILL, power loss) would leave
  nothing; a fragmented one keeps every whole fragment, losing at most the last quarter
  second.
* Every access unit handed out is Annex B with the SPS and PPS in front of each
  keyframe, as Foxglove requires: MP4 wants them once, in its header (FFmpeg then leaves
  them out of the packets), so they are put back from the encoder's extradata.
* Frames with an odd width or height are padded by one replicated pixel on the right or
  bottom, since 4:2:0 H.264 needs even sizes.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from hclt_cli.errors import OutputError

if TYPE_CHECKING:
    from av.container import OutputContainer
    from av.packet import Packet
    from av.video.codeccontext import VideoCodecContext
    from av.video.stream import VideoStream

ENCODER = "libx264"
PRESET = "ultrafast"
LIVE_TUNE = "zerolatency"
CRF = 23
"""x264's constant-quality factor (its default): visually clean overlays at modest size."""
FRAGMENT_S = 0.25
"""Seconds of video per MP4 fragment: the most a killed run loses of what the encoder had."""
KEYFRAME_S = 0.5
"""Seconds of frame time between keyframes, at most."""
MAX_THREADS = 4
"""x264 threads at most: past this a 720p frame gains little, and the other sinks and the
recovery search need cores too."""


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


def encoder_threads(cores: int, tracker_threads: int) -> int:
    """x264 threads for a run whose tracker uses ``tracker_threads`` of ``cores``: what is
    left once the tracker and the decoding (or camera) thread have a core each, at least
    one and at most :data:`MAX_THREADS`. More threads than free cores only make x264's
    threads and the tracker take turns (on this 2-core host a second thread measured
    1.02-1.03x with every output on, within the noise, and it changes the bitstream)."""
    return max(1, min(MAX_THREADS, cores - tracker_threads - 1))


@dataclass(frozen=True)
class EncoderSettings:
    """How x264 runs: see the module docstring for why these values."""

    preset: str = PRESET
    tune: str | None = None
    threads: int = 1

    @classmethod
    def for_run(cls, *, live: bool, cores: int, tracker_threads: int) -> EncoderSettings:
        """Files: :data:`PRESET`; live input: with :data:`LIVE_TUNE` as well."""
        return cls(tune=LIVE_TUNE if live else None, threads=encoder_threads(cores, tracker_threads))


@dataclass(frozen=True)
class AccessUnit:
    """One encoded frame: Annex B, with SPS and PPS in front when it is a keyframe."""

    data: bytes
    keyframe: bool
    seconds: float
    """The frame's own time, as its record gives it."""
    size: tuple[int, int]
    """Width and height of the encoded picture (after padding)."""


class H264Encoder:
    """Encode BGR frames of one size to H.264; with ``mp4``, also write them to that file as
    fragmented MP4. :meth:`encode` and :meth:`close` return the access units that came out."""

    def __init__(self, fps: float, width: int, height: int, settings: EncoderSettings,
                 mp4: Path | None = None) -> None:
        import av

        self.path = mp4
        self._size = (width + width % 2, height + height % 2)
        self._av = av
        rate = Fraction(fps).limit_denominator(1001)
        self._container: OutputContainer | None = None
        self._stream: VideoStream | None = None
        if mp4 is not None:
            try:
                container = av.open(str(mp4), "w", format="mp4", options={
                    "movflags": "frag_keyframe+empty_moov+default_base_moof",
                    "frag_duration": str(round(FRAGMENT_S * 1e6)), "flush_packets": "1"})
            except OSError as err:
                raise OutputError(f"cannot write video {mp4}: {err.strerror or err}") from None
            self._container = container
            stream = container.add_stream(ENCODER, rate=rate)
            assert isinstance(stream, av.VideoStream)
            self._stream = stream
            context: VideoCodecContext = stream.codec_context
        else:
            context = av.CodecContext.create(ENCODER, "w")  # type: ignore[assignment]
            context.time_base = 1 / rate
            context.framerate = rate
        context.width, context.height = self._size
        context.pix_fmt = "yuv420p"
        options = {"preset": settings.preset, "crf": str(CRF), "bf": "0",
                   "g": str(max(1, round(fps * KEYFRAME_S * 2)))}  # a backstop: keyframes are forced by time
        if settings.tune:
            options["tune"] = settings.tune
        context.options = options
        context.thread_count = settings.threads
        self._context = context
        self._pts = 0
        self._seconds: dict[int, float] = {}
        """Each frame in the encoder's hands: its time, by presentation index."""
        self._last_key_s: float | None = None
        self._open = True
        self._failed = False

    def encode(self, frame: np.ndarray, seconds: float, keyframe: bool = False) -> list[AccessUnit]:
        """Encode one BGR frame shown at ``seconds``: :meth:`picture`, then
        :meth:`encode_picture`."""
        return self.encode_picture(self.picture(frame), seconds, keyframe)

    def picture(self, frame: np.ndarray) -> np.ndarray:
        """The I420 picture x264 takes for a BGR frame, padded to even sizes. It touches no
        encoder state, so a thread other than the encoder's can make it."""
        width, height = self._size
        if frame.shape[1] != width or frame.shape[0] != height:
            frame = cv2.copyMakeBorder(frame, 0, height - frame.shape[0], 0, width - frame.shape[1],
                                       cv2.BORDER_REPLICATE)
        return np.asarray(cv2.cvtColor(frame, cv2.COLOR_BGR2YUV_I420), dtype=np.uint8)

    def encode_picture(self, yuv: np.ndarray, seconds: float, keyframe: bool = False) -> list[AccessUnit]:
        """Encode one :meth:`picture` shown at ``seconds``; ``keyframe`` forces one now (a
        viewer joined). Returns the access units the encoder finished (it may hold frames
        back with more than one thread)."""
        # The picture wraps ``yuv`` without a copy (from_ndarray copied it, about 1 ms at 720p
        # on the encoder's thread); x264 copies it in encode().
        picture = self._av.VideoFrame.from_numpy_buffer(yuv, format="yuv420p")
        picture.pts = self._pts
        last = self._last_key_s
        if keyframe or last is None or not last <= seconds < last + KEYFRAME_S - 1e-6:
            picture.pict_type = self._av.video.frame.PictureType.I
            self._last_key_s = seconds
        self._seconds[self._pts] = seconds
        self._pts += 1
        return self._finish(self._context.encode(picture))

    def _finish(self, packets: list[Packet]) -> list[AccessUnit]:
        """Annex B bytes of each packet, and each muxed into the MP4."""
        if self._failed:
            raise OutputError(f"cannot write video {self.path}: an earlier write failed")
        units = []
        for packet in packets:
            data = bytes(packet)
            if packet.is_keyframe and self._context.extradata:  # the MP4's header has them, not the packet
                data = bytes(self._context.extradata) + data
            seconds = self._seconds.pop(packet.pts, float("nan")) if packet.pts is not None else float("nan")
            units.append(AccessUnit(data, packet.is_keyframe, seconds, self._size))
        if self._container is not None and packets:
            for packet in packets:
                packet.stream = self._stream
            try:
                self._container.mux(packets)
            except OSError as err:
                self._failed = True  # FFmpeg's muxer must not be used again: it crashes the process
                raise OutputError(f"cannot write video {self.path}: {err.strerror or err}") from None
        return units

    def close(self) -> list[AccessUnit]:
        """Flush the encoder and finish the file; idempotent; returns the last access units.
        After a failed write the muxer is left alone (FFmpeg crashes when a failed muxer is
        flushed or closed); what was written before the failure stays readable."""
        if not self._open:
            return []
        self._open = False
        try:
            return [] if self._failed else self._finish(self._context.encode(None))
        finally:
            if self._container is not None and not self._failed:
                self._container.close()

