"""The run loop of ``hclt track`` and ``hclt profile``: frames in, records out, sinks fed.

It owns no files and prints nothing. It times each part of a frame's life — waiting for
or decoding the frame, the tracker step, each sink — so that the FPS report and
``hclt profile`` can say where the time went, and it stops cleanly on request (Ctrl-C,
SIGTERM, a dead stream) so that the caller can close every sink and keep what was
written readable.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Generator, Iterator
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar

import numpy as np

from hclt_cli.timings import Timings

R = TypeVar("R")
"""What a stepper returns for a frame and its sinks take: a
:class:`~hclt_cli.loop.record.FrameRecord`, or
several targets' records together (:class:`~hclt_cli.loop.targets.FrameTargets`)."""
R_in = TypeVar("R_in", contravariant=True)
R_out = TypeVar("R_out", covariant=True)


class Sink(Protocol[R_in]):
    """Something that takes every processed frame and its record (video, CSV, MCAP)."""

    name: str

    def write(self, frame: np.ndarray, record: R_in) -> None: ...

    def close(self) -> None: ...


class FrameLike(Protocol):
    image: np.ndarray
    index: int
    timestamp: float


class Stepper(Protocol[R_out]):
    def step(self, frame: np.ndarray, frame_index: int | None = None, timestamp: float = ...) -> R_out: ...


@dataclass
class RunStats:
    """Per-frame timings of a run (milliseconds, in bounded memory: :class:`Timings`) and
    how it ended; :meth:`keeping_every_value` for a measurement run that needs them all."""

    capture_ms: Timings = field(default_factory=Timings)
    """Time spent waiting for / decoding the next frame."""
    track_ms: Timings = field(default_factory=Timings)
    sink_ms: dict[str, Timings] = field(default_factory=dict)
    frame_ms: Timings = field(default_factory=Timings)
    """Whole frame: capture + track + every sink."""
    wall_s: float = 0.0
    cpu_s: float = 0.0
    """Process CPU time (all threads) over the run."""
    end_reason: str = ""

    @classmethod
    def keeping_every_value(cls) -> RunStats:
        return cls(capture_ms=Timings(keep_all=True), track_ms=Timings(keep_all=True),
                   frame_ms=Timings(keep_all=True))

    @property
    def frames(self) -> int:
        return len(self.track_ms)


def track_frames(frames: Iterator[FrameLike], tracker: Stepper[R], sinks: list[Sink[Any]], stats: RunStats, *,
                 stop: threading.Event,
                 whole: Callable[[], AbstractContextManager[object]] = nullcontext,
                 ) -> Generator[tuple[FrameLike, R], None, None]:
    """Track every frame ``frames`` yields until it ends or ``stop`` is set, yielding each
    frame with its record once every sink has it, and filling the caller's ``stats`` as
    it goes (so they are there even when a sink raises).

    ``stats.end_reason`` becomes ``"stopped"`` when ``stop`` ended the run; otherwise
    the caller fills it from the source. Exceptions propagate; the caller closes the
    sinks in ``finally``. Each frame's writes run inside ``whole()``, which the caller can
    use to keep an abort from splitting them, so every sink ends on the same frame.
    ``hclt track``, ``hclt profile`` and the library's ``track()`` all run this loop.
    """
    for sink in sinks:
        stats.sink_ms.setdefault(sink.name, Timings(keep_all=stats.track_ms.keep_all))
    start, cpu_start = time.perf_counter(), time.process_time()
    try:
        while not stop.is_set():
            t0 = time.perf_counter()
            item = next(frames, None)
            t1 = time.perf_counter()
            if item is None:
                break
            record = tracker.step(item.image, item.index, item.timestamp)
            t2 = time.perf_counter()
            t_prev = t2
            with whole():
                for sink in sinks:
                    sink.write(item.image, record)
                    now = time.perf_counter()
                    stats.sink_ms[sink.name].append((now - t_prev) * 1000.0)
                    t_prev = now
                stats.capture_ms.append((t1 - t0) * 1000.0)
                stats.track_ms.append((t2 - t1) * 1000.0)
                stats.frame_ms.append((t_prev - t0) * 1000.0)
            yield item, record
        if stop.is_set():
            stats.end_reason = "stopped"
    finally:
        stats.wall_s = time.perf_counter() - start
        stats.cpu_s = time.process_time() - cpu_start
