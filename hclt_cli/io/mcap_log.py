"""The MCAP log (``<out>/track.mcap``, or ``--mcap FILE``): a run that Foxglove opens and
overlays with no setup.

Three topics, all JSON-encoded with their JSON Schemas registered in the file:

* ``/camera/image`` — the camera's images, one of:

  - ``foxglove.CompressedVideo`` (``video=True``, the default of ``hclt track``): the
    annotated H.264 stream, the very access units the MP4 holds
    (:class:`~hclt_cli.io.video_sink.AnnotatedVideoSink` hands them over through
    :meth:`McapLog.write_video`), so a frame is encoded once for both files. A chunk is
    closed before each keyframe, so every chunk starts with one and decodes on its own;
  - ``foxglove.CompressedImage``, JPEG of the frame as decoded, every ``image_every``-th
    logged frame (``None`` writes no images), for tools that want single pictures;

  frame ``camera`` either way;
* ``/hclt/annotations`` — ``foxglove.ImageAnnotations`` with the same timestamp as the
  image, which is how Foxglove's Image panel pairs them: the box as a closed polygon
  coloured by state, the search region, a text with state, detector and ``Q_t``, plus any
  :class:`~hclt_cli.io.foxglove.Polyline` / :class:`~hclt_cli.io.foxglove.Circle` the
  caller adds (the recovery fan, its candidates);
* ``/hclt/state`` — ``hclt.FrameRecord``: every field of the per-frame record, with a
  JSON Schema generated from the dataclass, so a new field appears here without edits.

The run's parameters and profile go into MCAP metadata records. :meth:`McapLog.close`
finishes the file (summary, indexes, CRCs); the caller calls it in ``finally`` so that
Ctrl-C, an error or a dead stream still leave a complete file. A process killed outright
loses the summary and the chunk in progress (at most :data:`CHUNK_SECONDS`, or the
keyframe interval with video); every earlier message is still there for a streaming
reader or ``mcap recover``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import threading
import typing
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import Writer

from hclt_cli.errors import OutputError
from hclt_cli.io import foxglove
from hclt_cli.io.atomic import open_error
from hclt_cli.io.draw import target_colour
from hclt_cli.io.foxglove import RGBA, Circle, Polyline
from hclt_cli.io.h264 import AccessUnit
from hclt_cli.io.jpeg import JpegOnce, encode_jpeg
from hclt_cli.io.overlays import candidate_point, fan_outline, search_region, sweep_tile
from hclt_cli.io.utf8 import utf8_text
from hclt_cli.loop.record import FrameRecord
from hclt_cli.loop.targets import FrameTargets
from hclt_cli.params import HCLTParams
from hclt_cli.version import __version__

IMAGE_TOPIC = "/camera/image"
ANNOTATIONS_TOPIC = "/hclt/annotations"
STATE_TOPIC = "/hclt/state"
FRAME_ID = "camera"
RECORD_SCHEMA_NAME = "hclt.FrameRecord"
CHUNK_SECONDS = 0.5
"""A chunk is closed once it spans this much log time: what a process killed outright loses,
whatever its frames weigh."""
CHUNK_BYTES = 1024 * 1024
"""...or once it holds about this many bytes (the library's default). The writer keeps an
index entry of about 650 bytes per chunk in memory until the file is finished, so chunks
are bounded by time rather than made small: 64 KiB chunks with 320x240 images were one
every 4 frames, 0.16 KB of memory a frame for as long as the run lasted."""
VIDEO_STALL_SECONDS = 2.0
"""With video, chunks close at keyframes, which come every half second of frame time while
any video flows; the chunk in progress is closed by time only once this much log time has
passed since the last access unit (an encoder that stopped delivering): long enough that
an encoder merely behind the records (a few queued frames of a slow camera) never splits a
group of pictures between two chunks."""
FALLBACK_FPS = 30.0
"""A record without a timestamp is placed at ``frame / FALLBACK_FPS`` seconds."""

STATE_COLORS: dict[str, RGBA] = {"NORMAL": (0.15, 0.85, 0.25, 1.0), "LOST": (0.95, 0.2, 0.2, 1.0)}
SEARCH_COLOR: RGBA = (1.0, 0.85, 0.1, 0.8)
TEXT_COLOR: RGBA = (1.0, 1.0, 1.0, 1.0)
RECOVERY_COLOR: RGBA = (0.86, 0.24, 0.86, 0.9)
"""The recovery fan and candidates (magenta, as in the annotated video)."""
SWEEP_COLOR: RGBA = (0.16, 0.78, 0.86, 0.8)
"""The global sweep's tile (cyan, as in the annotated video)."""
TEXT_BACKGROUND: RGBA = (0.0, 0.0, 0.0, 0.6)

Extra = Polyline | Circle


class McapLog:
    """Write one run to an MCAP file; see the module docstring for the topics.

    ``metadata`` maps a record name (``params``, ``profile``...) to its string pairs;
    ``video`` makes ``/camera/image`` the H.264 stream handed to :meth:`write_video`;
    otherwise ``image_every`` = N writes every N-th frame's image as JPEG (None: no
    images), and ``jpegs`` (keyed by the record's frame index) shares their encoding with
    the live view, so each frame is encoded once; ``state_schema`` replaces the state
    topic's (several targets' records carry their ``target``). ``write(frame, record)``
    makes it a pipeline sink like the CSV and video ones. In a threaded run the video
    arrives on the sink's own thread, queued by the encoder's
    (:class:`~hclt_cli.io.video_sink.VideoOnThread`); a caller may still hand it over from
    another thread than the records', so every write to the file holds a lock.
    """

    name = "mcap"
    frame_use = "optional"
    """A frame whose image a live run had to drop is still logged: annotations and state."""

    def __init__(
        self,
        path: Path,
        *,
        metadata: dict[str, dict[str, str]],
        image_every: int | None = 1,
        jpegs: JpegOnce | None = None,
        video: bool = False,
        state_schema: dict[str, Any] | None = None,
    ) -> None:
        if image_every is not None and image_every < 1:
            raise ValueError(f"image_every must be >= 1 or None, got {image_every}")
        self.path = Path(path)
        self.video = video
        self.image_every = None if video else image_every
        self._jpegs = jpegs
        self._lock = threading.Lock()
        self.frames = 0
        self._chunk_start: int | None = None
        """Log time (ns) of the first frame in the chunk in progress."""
        self._video_time = 0
        """Log time (ns) of the last access unit logged."""
        self._frame_size = (0, 0)
        """The last image's width and height, for the overlays of a frame logged without one."""
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file: IO[bytes] | None = self.path.open("wb")
        except OSError as err:
            raise open_error(self.path, err) from None
        self._writer = Writer(self._file, chunk_size=CHUNK_BYTES)
        try:
            self._writer.start(profile="", library="hclt")
            self._image = self._channel(IMAGE_TOPIC, foxglove.COMPRESSED_VIDEO_SCHEMA if video
                                        else foxglove.COMPRESSED_IMAGE_SCHEMA)
            self._annotations = self._channel(ANNOTATIONS_TOPIC, foxglove.IMAGE_ANNOTATIONS_SCHEMA)
            self._state = self._channel(STATE_TOPIC, state_schema or record_schema())
            for name, values in metadata.items():
                self._writer.add_metadata(utf8_text(name), {utf8_text(k): utf8_text(v) for k, v in values.items()})
        except BaseException:
            self._file.close()
            self.path.unlink(missing_ok=True)
            raise

    def _channel(self, topic: str, schema: dict[str, Any]) -> int:
        schema_id = self._writer.register_schema(
            name=schema["title"], encoding=SchemaEncoding.JSONSchema, data=encode_message(schema)
        )
        return self._writer.register_channel(
            topic=topic, message_encoding=MessageEncoding.JSON, schema_id=schema_id
        )

    def log(
        self,
        frame: np.ndarray | None,
        record: FrameRecord,
        extra_annotations: Iterable[Extra] | None = None,
    ) -> None:
        """Log one processed frame: its image (every ``image_every``-th, when given), its
        annotations and its record, all at the record's timestamp."""
        def build(jpeg: bytes | None) -> TargetsMessages:
            one = frame_messages(record, extra_annotations or (), jpeg)
            return TargetsMessages(one.log_time, one.image, one.annotations, [one.state])

        self.log_messages(frame, record.frame, build)

    def log_messages(self, frame: np.ndarray | None, frame_index: int,
                     build: Callable[[bytes | None], TargetsMessages]) -> None:
        """Log one frame's messages, made by ``build`` from the frame's JPEG (None when
        this frame carries no image): the image, the annotations, every state message."""
        if self._file is None:
            raise RuntimeError(f"{self.path}: log() after close()")
        jpeg = None
        if frame is not None and self.image_every and self.frames % self.image_every == 0:
            jpeg = self._jpegs.encode(frame_index, frame) if self._jpegs else encode_jpeg(frame)
        messages = build(jpeg)
        image = encode_message(messages.image) if messages.image is not None else None
        annotations = encode_message(messages.annotations)
        states = [encode_message(state) for state in messages.states]
        with self._lock:
            if image is not None:
                self._write(self._image, messages.log_time, image)
            self._write(self._annotations, messages.log_time, annotations)
            for state in states:
                self._write(self._state, messages.log_time, state)
            self.frames += 1
            self._end_chunk_by_time(messages.log_time)

    def wants_video(self) -> bool:
        return self.video

    def write_video(self, unit: AccessUnit) -> None:
        """Log one access unit of the H.264 stream at its frame's time; a keyframe starts a
        new chunk. A unit that arrives after :meth:`close` (the encoder flushed after an
        error closed the log first) is dropped: the file is finished."""
        stamp = foxglove.timestamp(unit.seconds)
        log_time = stamp["sec"] * 1_000_000_000 + stamp["nsec"]
        message = encode_message(foxglove.compressed_video(stamp, unit.data, FRAME_ID))
        with self._lock:
            if self._file is None:
                return
            if unit.keyframe and self._chunk_start is not None:
                self._flush_chunk()
            self._write(self._image, log_time, message)
            self._video_time = log_time
            self._end_chunk_by_time(log_time)

    def _end_chunk_by_time(self, log_time: int) -> None:
        """Close the chunk in progress once it spans :data:`CHUNK_SECONDS`; with video, once
        :data:`VIDEO_STALL_SECONDS` have passed since the last access unit."""
        if self._chunk_start is None or log_time < self._chunk_start:
            self._chunk_start = log_time
        elif self.video:
            if log_time - max(self._chunk_start, self._video_time) >= VIDEO_STALL_SECONDS * 1e9:
                self._flush_chunk()
        elif log_time - self._chunk_start >= CHUNK_SECONDS * 1e9:
            self._flush_chunk()

    def _flush_chunk(self) -> None:
        try:
            self._writer.flush()
        except OSError as err:
            raise self._output_error(err) from None
        self._chunk_start = None

    def write(self, frame: np.ndarray, record: FrameRecord) -> None:
        """The pipeline sink's call: :meth:`log` with the recovery fan and its last
        candidate while the search runs, and the sweep's tile, as extra annotations."""
        self._frame_size = (frame.shape[1], frame.shape[0])
        self.log(frame, record, overlay_extras(record, self._frame_size))

    def write_record(self, record: FrameRecord) -> None:
        """:meth:`write` for a frame whose image was dropped: its annotations and state."""
        self.log(None, record, overlay_extras(record, self._frame_size))

    def _write(self, channel: int, log_time: int, data: bytes) -> None:
        try:
            self._writer.add_message(
                channel_id=channel, log_time=log_time, publish_time=log_time, data=data,
                sequence=self.frames,
            )
        except OSError as err:
            raise self._output_error(err) from None

    def _output_error(self, err: OSError) -> OutputError:
        return OutputError(f"cannot write {self.path}: {err.strerror or err}")

    def close(self) -> None:
        """Finish the file (summary and indexes) and close it; idempotent."""
        with self._lock:
            if self._file is None:
                return
            file, self._file = self._file, None
        try:
            try:
                self._writer.finish()
            finally:
                file.close()
        except OSError as err:
            raise self._output_error(err) from None

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class McapSink(McapLog):
    """:class:`McapLog` with the metadata of an ``hclt track`` run built from its
    parameters (:func:`run_metadata`)."""

    def __init__(
        self, path: Path, *, params: HCLTParams, profile: str, source: str, image_every: int | None = 1,
        jpegs: JpegOnce | None = None, video: bool = False,
    ) -> None:
        super().__init__(path, metadata=run_metadata(params, profile, source), image_every=image_every, jpegs=jpegs,
                         video=video)


class McapTargetsSink:
    """The MCAP log of a run with several targets
    (:class:`~hclt_cli.loop.targets.FrameTargets`): the images as for one target (the
    H.264 stream handed to :meth:`write_video`, or JPEGs), and per frame one
    ``/hclt/annotations`` message holding every target's box, search region and label in
    the target's own colour (Foxglove pairs one annotation message with each image), and
    one ``/hclt/state`` message per target, its record with a ``target`` field (1, 2, ...)."""

    name = "mcap"
    frame_use = "optional"

    def __init__(
        self, path: Path, *, params: HCLTParams, profile: str, source: str, image_every: int | None = 1,
        jpegs: JpegOnce | None = None, video: bool = False,
    ) -> None:
        self._log = McapLog(path, metadata=run_metadata(params, profile, source), image_every=image_every,
                            jpegs=jpegs, video=video, state_schema=targets_state_schema())
        self.path = self._log.path
        self._frame_size = (0, 0)

    def write(self, frame: np.ndarray, targets: FrameTargets) -> None:
        self._frame_size = (frame.shape[1], frame.shape[0])
        self._log.log_messages(frame, targets.frame, lambda jpeg: targets_messages(targets, self._frame_size, jpeg))

    def write_record(self, targets: FrameTargets) -> None:
        self._log.log_messages(None, targets.frame, lambda jpeg: targets_messages(targets, self._frame_size, jpeg))

    def wants_video(self) -> bool:
        return self._log.wants_video()

    def write_video(self, unit: AccessUnit) -> None:
        """One access unit of the H.264 stream, every target drawn in it
        (:class:`~hclt_cli.io.video_sink.TargetsVideoSink`)."""
        self._log.write_video(unit)

    def close(self) -> None:
        self._log.close()


def targets_state_schema() -> dict[str, Any]:
    """The state topic's schema with several targets: the record's, and ``target``."""
    schema = record_schema()
    return {**schema, "properties": {"target": {"type": "integer"}, **schema["properties"]},
            "required": ["target", *schema["required"]]}


def run_metadata(params: HCLTParams, profile: str, source: str) -> dict[str, dict[str, str]]:
    """Two metadata records: ``params`` (every parameter as ``group.name``, the names
    ``--param`` takes) and ``run`` (profile, source, hclt version)."""
    flat = {
        f"{group}.{name}": str(value)
        for group, values in params.as_dict().items()
        for name, value in values.items()
    }
    return {"params": flat, "run": {"profile": profile, "source": source, "hclt": __version__}}


# -- message contents ---------------------------------------------------------------------


@dataclass(frozen=True)
class FrameMessages:
    """One frame's messages, as the MCAP log and the live view send them."""

    log_time: int
    """Nanoseconds: the record's timestamp (or its frame at :data:`FALLBACK_FPS`)."""
    image: dict[str, Any] | None
    annotations: dict[str, Any]
    state: dict[str, Any]


def record_seconds(record: FrameRecord | FrameTargets) -> float:
    """The time a frame is logged at: its record's timestamp (several targets share their
    frame's), or its index at :data:`FALLBACK_FPS` when it has none."""
    return record.timestamp if math.isfinite(record.timestamp) else record.frame / FALLBACK_FPS


def frame_messages(record: FrameRecord, extras: Iterable[Extra], jpeg: bytes | None) -> FrameMessages:
    stamp = foxglove.timestamp(record_seconds(record))
    image = foxglove.compressed_image(stamp, jpeg, FRAME_ID) if jpeg is not None else None
    return FrameMessages(stamp["sec"] * 1_000_000_000 + stamp["nsec"], image,
                         image_annotations(stamp, record, extras), record_message(record))


@dataclass(frozen=True)
class TargetsMessages:
    """One frame of several targets' messages: one image, one annotation message, one
    state message per target."""

    log_time: int
    image: dict[str, Any] | None
    annotations: dict[str, Any]
    states: list[dict[str, Any]]


def targets_messages(targets: FrameTargets, frame_size: tuple[int, int], jpeg: bytes | None) -> TargetsMessages:
    """The messages of one frame of several targets (``frame_size``: width, height, for
    the recovery fans)."""
    records = targets.records
    first = frame_messages(records[0], (), jpeg)
    stamp = foxglove.timestamp(record_seconds(targets))
    merged: dict[str, list[dict[str, Any]]] = {"circles": [], "points": [], "texts": []}
    for target, record in enumerate(records, start=1):
        colour = target_rgba(target)
        one = image_annotations(stamp, record, overlay_extras(record, frame_size), colour=colour,
                                label=f"{target} ")
        for key in merged:
            merged[key].extend(one[key])
    states = [{"target": target, **record_message(record)} for target, record in enumerate(records, start=1)]
    return TargetsMessages(first.log_time, first.image, merged, states)


def target_rgba(target: int) -> RGBA:
    """Target ``target``'s colour, as in the annotated video."""
    b, g, r = target_colour(target)
    return (r / 255.0, g / 255.0, b / 255.0, 1.0)


def overlay_extras(record: FrameRecord, frame_size: tuple[int, int]) -> list[Extra]:
    """The recovery fan and its last candidate while the search runs, and the sweep's
    tile, as extra annotations (``frame_size``: width, height)."""
    extras: list[Extra] = []
    fan = fan_outline(record, *frame_size)
    if fan is not None:
        extras.append(Polyline(fan, RECOVERY_COLOR, closed=True))
    cand = candidate_point(record)
    if cand is not None:
        extras.append(Circle(cand, 10.0, RECOVERY_COLOR, thickness=2.0))
    tile = sweep_tile(record)
    if tile is not None:
        extras.append(Polyline(tile, SWEEP_COLOR, closed=True))
    return extras



def image_annotations(
    stamp: dict[str, int], record: FrameRecord, extras: Iterable[Extra], *, colour: RGBA | None = None,
    label: str = "",
) -> dict[str, Any]:
    """``foxglove.ImageAnnotations`` for one record; ``colour`` replaces the box's state
    colour and ``label`` goes before the text (a target's, when there are several).

    The search rectangle is the region's centre and the target size it was built from
    (:func:`~hclt_cli.io.overlays.search_region`: the FD's centre on an FD frame); the
    detector's own context multiple is not in the record.
    The state text sits just above the box, or at the top-left corner when there is none.
    """
    points: list[dict[str, Any]] = []
    circles: list[dict[str, Any]] = []
    region = search_region(record)
    search = foxglove.rectangle(*region) if region is not None else None
    if search:
        points.append(foxglove.points_annotation(stamp, foxglove.LINE_LOOP, search, SEARCH_COLOR, 1.0))
    box = foxglove.rectangle(
        record.x + record.w / 2, record.y + record.h / 2, record.w, record.h
    )
    state_color = colour or STATE_COLORS.get(record.state, SEARCH_COLOR)
    if box:
        points.append(foxglove.points_annotation(stamp, foxglove.LINE_LOOP, box, state_color, 2.0))
    for extra in extras:
        if isinstance(extra, Polyline):
            kind = foxglove.LINE_LOOP if extra.closed else foxglove.LINE_STRIP
            points.append(foxglove.points_annotation(stamp, kind, extra.points, extra.color, extra.thickness))
        else:
            circles.append(foxglove.circle_annotation(stamp, extra))
    q_t = f"{record.q_t:.2f}" if math.isfinite(record.q_t) else "-"
    text = f"{label}{record.state} {record.detector} Q_t={q_t}"
    anchor = (box[0][0], max(box[0][1] - 4.0, 14.0)) if box else (4.0, 18.0)
    texts = [foxglove.text_annotation(stamp, anchor, text, 14.0, TEXT_COLOR, TEXT_BACKGROUND)]
    return {"circles": circles, "points": points, "texts": texts}


def record_message(record: FrameRecord) -> dict[str, Any]:
    """The record as a JSON object. Values are cast to their field's type (the loop may
    hand NumPy scalars, which JSON cannot encode), and NaN (no value) becomes ``null``,
    as JSON has no NaN."""
    out: dict[str, Any] = {}
    for name, kind in _record_types().items():
        value = kind(getattr(record, name))
        out[name] = None if kind is float and not math.isfinite(value) else value
    return out


_JSON_TYPES: dict[type, dict[str, Any]] = {
    bool: {"type": "boolean"},
    int: {"type": "integer"},
    float: {"type": ["number", "null"]},
    str: {"type": "string"},
}


@lru_cache(maxsize=1)
def _record_types() -> dict[str, type]:
    """Each record field's Python type, from its annotation (looked up once)."""
    hints = typing.get_type_hints(FrameRecord)
    return {f.name: hints[f.name] for f in dataclasses.fields(FrameRecord)}


def record_schema() -> dict[str, Any]:
    """JSON Schema of :func:`record_message`, from the record's field annotations."""
    properties = {name: dict(_JSON_TYPES[kind]) for name, kind in _record_types().items()}
    return {
        "title": RECORD_SCHEMA_NAME,
        "description": (FrameRecord.__doc__ or "").strip(),
        "type": "object",
        "properties": properties,
        "required": list(properties),
    }


def encode_message(value: dict[str, Any]) -> bytes:
    """Compact strict JSON, as every topic carries its messages."""
    return json.dumps(value, allow_nan=False, separators=(",", ":")).encode()
