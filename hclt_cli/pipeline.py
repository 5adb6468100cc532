"""The frame loop of a run (:mod:`hclt_cli.runner`): frames in, records out, sinks fed.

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
from typing import Any, TypeVar

from hclt_cli.io import stage_trace
from hclt_cli.io.sink import Sink
from hclt_cli.io.sources import SourceFrame
from hclt_cli.run_stats import RunStats
from hclt_cli.timings import Timings
from hclt_cli.tracking import Stepper

R = TypeVar("R")
"""What the stepper returns for a frame and the sinks take (:mod:`hclt_cli.tracking`)."""


def track_frames(frames: Iterator[SourceFrame], tracker: Stepper[R], sinks: list[Sink[Any]], stats: RunStats, *,
                 stop: threading.Event,
                 whole: Callable[[], AbstractContextManager[object]] = nullcontext,
                 ) -> Generator[tuple[SourceFrame, R], None, None]:
    """Track every frame ``frames`` yields until it ends or ``stop`` is set, yielding each
    frame with its record once every sink has it, and filling the caller's ``stats`` as
    it goes (so they are there even when a sink raises).

    ``stats.end_reason`` becomes ``"stopped"`` when ``stop`` ended the run; otherwise
    the caller fills it from the source. Exceptions propagate; the caller closes the
    sinks in ``finally``. Each frame's writes run inside ``whole()``, which the caller can
    use to keep an abort from splitting them, so every sink ends on the same frame.
    """
    for sink in sinks:
        stats.sink_ms.setdefault(sink.name, Timings(keep_all=stats.track_ms.keep_all))
    clock = stage_trace.stage("track loop")
    stage_trace.loop_started()
    start, cpu_start = time.perf_counter(), time.process_time()
    try:
        while not stop.is_set():
            clock.enter("in")
            t0 = time.perf_counter()
            item = next(frames, None)
            t1 = time.perf_counter()
            if item is None:
                break
            clock.enter("work")
            record = tracker.step(item.image, item.index, item.timestamp)
            t2 = time.perf_counter()
            clock.enter("out")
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
        clock.finish()
        stats.wall_s = time.perf_counter() - start
        stats.cpu_s = time.process_time() - cpu_start
