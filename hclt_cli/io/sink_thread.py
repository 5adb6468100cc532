"""Outputs off the tracking thread: each sink writes on a thread of its own.

Encoding a 720p frame for the annotated video or the MCAP log costs more than a tracker
step, and both encoders release the GIL, so a sink behind a queue lets the tracker go on
while the other core encodes. What a sink does when it cannot keep up is the caller's
choice, made once per run:

* **file input** (``drop_frames=False``): back-pressure. The loop waits for room, so no
  output loses anything and every output is the one a run without threads would write.
* **live input** (``drop_frames=True``): the loop never waits for an image. A sink whose
  frame slots are all taken drops *this frame's image*: the annotated video skips the
  frame, the MCAP log keeps the frame's annotations and state but not its picture.
  Records are never dropped, so the CSV and the MCAP state topic stay complete; every
  dropped image is counted (:meth:`SinkThread.report`).

A sink declares what it needs of the frame with ``frame_use``: ``"none"`` (the CSV: it
never holds an image), ``"optional"`` (the MCAP log: it can log a record without its
image) or ``"required"`` (the video, the default); the first two take a record without
its image through ``write_record(record)``. An error in a sink's thread is raised
to the loop by the next :meth:`SinkThread.write` or by :meth:`SinkThread.close`, as the
sink itself would have raised it.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from typing import Any, Literal

import numpy as np

from hclt_cli.io import stage_trace
from hclt_cli.io.sink import Sink
from hclt_cli.loop.record import FrameRecord
from hclt_cli.timings import Timings

FrameUse = Literal["none", "optional", "required"]

FRAME_SLOTS = 8
"""Images a sink may have queued: enough to ride out an encoder's slow frame (a keyframe, a
disk flush); at 720p this is about 22 MB per sink."""
BACKLOG = 1024
"""Records a sink may have queued (each small); past this even a live loop waits, as a sink
that far behind on records alone is stalled, not slow."""


class _Close:
    """The queue's last item."""


class _Call:
    """A queued call to run on the sink's thread, in order with its writes."""

    def __init__(self, fn: Callable[[], None]) -> None:
        self.fn = fn


class SinkThread:
    """``sink`` behind a bounded queue, written on its own thread; a :class:`Sink` itself.

    Frames are queued by reference, not copied: the loop must not draw on or reuse a frame
    after handing it over (no part of hclt does; sources hand out a new array per frame).
    """

    def __init__(self, sink: Sink, *, drop_frames: bool, frame_slots: int = FRAME_SLOTS,
                 backlog: int = BACKLOG) -> None:
        self.sink = sink
        self.name = sink.name
        self.path = getattr(sink, "path", None)
        self.frame_use: FrameUse = getattr(sink, "frame_use", "required")
        self._write_record = getattr(sink, "write_record", None)
        if self.frame_use != "required" and self._write_record is None:
            raise TypeError(f"sink {self.name!r} has frame_use {self.frame_use!r} but no write_record()")
        self.drop_frames = drop_frames
        self.written = 0
        self.images_dropped = 0
        self.write_ms = Timings()
        """The sink's own time per write, on its thread."""
        self._slots = threading.BoundedSemaphore(frame_slots)
        self._queue: queue.Queue[tuple[np.ndarray | None, FrameRecord] | _Call | _Close] = queue.Queue(maxsize=backlog)
        self._error: BaseException | None = None
        self._error_raised = False
        self._closed = False
        self._clock = stage_trace.stage(f"{self.name} sink")
        self._thread = threading.Thread(target=self._work, name=f"hclt-{self.name}-sink", daemon=True)
        self._thread.start()

    def write(self, frame: np.ndarray | None, record: FrameRecord) -> None:
        self._raise_error()
        if self.frame_use == "none":
            frame = None
        elif not self._slots.acquire(blocking=False):
            if self.drop_frames:
                self.images_dropped += 1
                if self.frame_use == "required":
                    return
                frame = None
            else:
                t0 = time.perf_counter()
                self._slots.acquire()
                self._clock.add("loop blocked on full slots", time.perf_counter() - t0)
        self._queue.put((frame, record))

    def call(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` on the sink's thread, after everything queued before it (another
        thread's output meant for this sink, so that it costs this thread's time, not the
        caller's). Dropped once the sink is closed, as the sink would refuse it then; an
        error in it is the sink's error."""
        if not self._closed:
            self._queue.put(_Call(fn))

    def _work(self) -> None:
        clock = self._clock
        while True:
            clock.enter("in")
            item = self._queue.get()
            if isinstance(item, _Close):
                clock.finish()
                return
            clock.enter("work")
            if isinstance(item, _Call):
                try:
                    if self._error is None:
                        item.fn()
                except BaseException as err:  # raised again on the loop's thread
                    self._error = err
                continue
            frame, record = item
            try:
                if self._error is None:
                    t0 = time.perf_counter()
                    if frame is None:
                        assert self._write_record is not None  # frames are dropped only for these sinks
                        self._write_record(record)
                    else:
                        self.sink.write(frame, record)
                    self.write_ms.append((time.perf_counter() - t0) * 1000.0)
                    self.written += 1
            except BaseException as err:  # raised again on the loop's thread
                self._error = err
            finally:
                if frame is not None:
                    self._slots.release()

    def _raise_error(self) -> None:
        if self._error is not None and not self._error_raised:
            self._error_raised = True
            raise self._error

    def close(self) -> None:
        """Write everything queued, then close the sink; idempotent. Raises the sink's
        error if one happened and was not raised yet."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(_Close())
        self._thread.join()
        try:
            self.sink.close()
        finally:
            self._raise_error()

    def report(self) -> dict[str, Any]:
        """What the run's report says of this sink: records written, images dropped
        (live input only) and the sink's own write time, with what the sink itself
        reports (its own ``report()``, such as the video's encoder thread); images the
        sink dropped further on count among this thread's."""
        own = dict(getattr(self.sink, "report", dict)())
        dropped = self.images_dropped + own.pop("images_dropped", 0)
        return {"written": self.written, "images_dropped": dropped, "write_ms": self.write_ms.summary(), **own}
