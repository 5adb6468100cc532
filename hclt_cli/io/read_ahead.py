"""Decode a file ahead of the tracker, on a thread of its own.

Decoding a 720p frame costs about as much as a cheap tracker step, and OpenCV releases
the GIL while it decodes, so a reader thread that keeps a few frames ready lets the
second core decode while the first tracks. The queue is bounded: a file is never read
faster than it is tracked by more than ``depth`` frames, so memory stays flat however long
the file is.

Only files and folders are read ahead. Live sources already have a capture thread whose
one-frame slot *must* drop stale frames; a queue in front of the tracker would make it
track the past.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterator
from typing import Generic, TypeVar

from hclt_cli.io import stage_trace

T = TypeVar("T")

DEFAULT_DEPTH = 4
"""Frames decoded ahead: enough to hide one slow decode (a keyframe) behind the tracker."""


class _End:
    """The reader's last item: the iterator ended, or raised ``error``."""

    def __init__(self, error: BaseException | None = None) -> None:
        self.error = error


class ReadAhead(Generic[T]):
    """Iterate ``items`` on a reader thread, ``depth`` items ahead of the consumer.

    Items come out in order; an exception raised by ``items`` is raised to the consumer
    at the place it happened, after the items before it. :meth:`close` (idempotent, also
    the context manager's exit) stops the reader and waits for it, so that whatever the
    underlying iterator holds (an open video file) is released before its owner closes it.
    """

    def __init__(self, items: Iterator[T], depth: int = DEFAULT_DEPTH) -> None:
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self._items = items
        self._queue: queue.Queue[T | _End] = queue.Queue(maxsize=depth)
        self._closing = threading.Event()
        self._done = False
        self._clock = stage_trace.stage("read-ahead")
        self._thread = threading.Thread(target=self._read, name="hclt-read-ahead", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        end = _End()
        clock = self._clock
        clock.enter("work")  # decoding: the for loop's next()
        try:
            for item in self._items:
                clock.enter("out")
                if not self._offer(item):
                    return
                clock.enter("work")
        except BaseException as err:  # handed to the consumer, who decides what it means
            end = _End(err)
        finally:
            close = getattr(self._items, "close", None)
            if close is not None:
                close()  # a generator's finally (releasing its file) runs here, on this thread
            clock.finish()
        self._offer(end)

    def _offer(self, item: T | _End) -> bool:
        """Queue ``item``, waiting for room; False once the consumer has closed."""
        while not self._closing.is_set():
            try:
                self._queue.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def __iter__(self) -> Iterator[T]:
        return self

    def __next__(self) -> T:
        if self._done:
            raise StopIteration
        item = self._queue.get()
        if isinstance(item, _End):
            self._done = True
            if item.error is not None:
                raise item.error
            raise StopIteration
        return item

    def close(self) -> None:
        self._closing.set()
        self._thread.join()
        self._done = True

    def __enter__(self) -> ReadAhead[T]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
