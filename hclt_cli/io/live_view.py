"""The live view (``hclt track --live [HOST:]PORT``): the MCAP log's topics, served while
the run goes on over Foxglove's WebSocket protocol, so Foxglove (``Open connection`` →
``ws://HOST:PORT``) shows the image with the box, search region, state and recovery fan
as they happen.

The server is Foxglove's own SDK (``foxglove-sdk``, ``pip install 'hclt[live]'``): it
speaks the protocol, advertises the channels with their JSON Schemas, and keeps a bounded
backlog per client, dropping what a slow client cannot take. The messages are the MCAP
log's, byte for byte (:func:`~hclt_cli.io.mcap_log.frame_messages`), so a recording and
a live view of one run show the same thing.

The images follow the MCAP log's choice. With ``video`` they are the annotated H.264
stream (``foxglove.CompressedVideo``), the access units the video sink encodes for the
MP4 and the log (:meth:`LiveView.write_video`); a viewer starts at the next keyframe,
and with no other output wanting the stream the encoder runs only while someone watches,
at most :data:`IMAGE_FPS` frames a second.
Otherwise they are JPEGs of the decoded frame, at most :data:`IMAGE_FPS` a second, shared
with the MCAP log (:class:`~hclt_cli.io.jpeg.JpegOnce`).

A viewer must never slow the tracker: nothing is built for a topic no client subscribes
to (a run with ``--live`` and nobody watching costs nothing but the server thread), and
the sink always runs on its own thread with images dropped when it falls behind, for file
input too (:class:`~hclt_cli.io.sink_thread.SinkThread`).
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from hclt_cli.errors import InputError, OutputError
from hclt_cli.io import foxglove as schemas
from hclt_cli.io.address import shown_host
from hclt_cli.io.h264 import AccessUnit
from hclt_cli.io.jpeg import JpegOnce, encode_jpeg
from hclt_cli.io.mcap_log import (
    ANNOTATIONS_TOPIC,
    FRAME_ID,
    IMAGE_TOPIC,
    STATE_TOPIC,
    encode_message,
    frame_messages,
    overlay_extras,
    record_schema,
)
from hclt_cli.loop.record import FrameRecord

IMAGE_FPS = 15.0
"""Images sent per second at most (JPEGs, or the frames of a stream encoded for the live
view alone): enough to watch, while a file tracked several times faster than a camera
would otherwise cost an encoding per frame for a viewer who sees a fraction of them (the
box, state and annotations still go out every frame)."""
STOP_WAIT_S = 0.25
"""How long the end of a run waits for the server to close its connections."""
BACKLOG = 64
"""Messages the server queues per client before dropping (about 20 frames)."""


class LiveView:
    """A Foxglove WebSocket server on ``host:port`` and a pipeline sink that publishes each
    frame to it; ``url`` is where a viewer connects (with the port actually bound)."""

    name = "live"
    frame_use = "optional"

    def __init__(self, host: str, port: int, *, jpegs: JpegOnce | None = None, video: bool = False) -> None:
        try:
            import foxglove
        except ImportError:
            raise InputError("--live needs Foxglove's SDK: pip install 'hclt[live]'") from None
        self._context = foxglove.Context()
        try:
            self._server = foxglove.start_server(name="hclt", host=host, port=port, context=self._context,
                                                 message_backlog_size=BACKLOG)
        except Exception as err:  # the SDK raises its own error type for a port in use or a bad address
            raise OutputError(f"--live {shown_host(host)}:{port}: cannot serve there: {err}") from None
        self.url = f"ws://{shown_host(host)}:{self._server.port}"
        self._jpegs = jpegs
        self.video = video
        self._video_started = False
        """Whether the image topic's viewers have had a keyframe to start from."""
        self._frame_size = (0, 0)
        self._next_image_s = 0.0
        image_schema = schemas.COMPRESSED_VIDEO_SCHEMA if video else schemas.COMPRESSED_IMAGE_SCHEMA
        self._channels = {
            topic: foxglove.Channel(topic, schema=schema, message_encoding="json", context=self._context)
            for topic, schema in ((IMAGE_TOPIC, image_schema),
                                  (ANNOTATIONS_TOPIC, schemas.IMAGE_ANNOTATIONS_SCHEMA),
                                  (STATE_TOPIC, record_schema()))
        }
        self.sent = 0

    def write(self, frame: np.ndarray, record: FrameRecord) -> None:
        self._frame_size = (frame.shape[1], frame.shape[0])
        self._publish(frame, record)

    def write_record(self, record: FrameRecord) -> None:
        self._publish(None, record)

    def wants_video(self) -> bool:
        """With ``video``: whether a viewer subscribes to the images now."""
        channel = self._channels.get(IMAGE_TOPIC)
        watched = self.video and channel is not None and channel.has_sinks()
        if not watched:
            self._video_started = False
        return watched

    def write_video(self, unit: AccessUnit) -> None:
        """Publish one access unit of the H.264 stream, from the first keyframe a viewer can
        decode on (called on the video sink's thread; the SDK's channels are thread-safe)."""
        channel = self._channels.get(IMAGE_TOPIC)
        if channel is None or not self.wants_video():
            return
        self._video_started = self._video_started or unit.keyframe
        if self._video_started:
            stamp = schemas.timestamp(unit.seconds)
            channel.log(encode_message(schemas.compressed_video(stamp, unit.data, FRAME_ID)),
                        log_time=stamp["sec"] * 1_000_000_000 + stamp["nsec"])

    def watched_topics(self) -> set[str]:
        """The topics some viewer subscribes to now (nothing is built for the others)."""
        return {topic for topic, channel in self._channels.items() if channel.has_sinks()}

    def _publish(self, frame: np.ndarray | None, record: FrameRecord) -> None:
        watched = self.watched_topics()
        if not watched:
            return
        jpeg = None
        now = time.monotonic()
        if frame is not None and not self.video and IMAGE_TOPIC in watched and now >= self._next_image_s:
            self._next_image_s = now + 1.0 / IMAGE_FPS
            jpeg = self._jpegs.encode(record.frame, frame) if self._jpegs else encode_jpeg(frame)
        messages = frame_messages(record, overlay_extras(record, self._frame_size), jpeg)
        by_topic: dict[str, dict[str, Any] | None] = {IMAGE_TOPIC: messages.image,
                                                      ANNOTATIONS_TOPIC: messages.annotations,
                                                      STATE_TOPIC: messages.state}
        for topic in watched:
            message = by_topic[topic]
            if message is not None:
                self._channels[topic].log(encode_message(message), log_time=messages.log_time)
        self.sent += 1

    def close(self) -> None:
        """Stop the server (viewers see the connection close); idempotent. The SDK's stop
        waits for every client to take its close, which a viewer that stopped reading never
        does, so it runs on a daemon thread given :data:`STOP_WAIT_S`."""
        if not self._channels:
            return
        for channel in self._channels.values():
            channel.close()
        self._channels = {}
        stopping = threading.Thread(target=self._server.stop, name="hclt-live-stop", daemon=True)
        stopping.start()
        stopping.join(STOP_WAIT_S)
