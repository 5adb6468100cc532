"""Stage 1 of HCLT on live input: rate-matched sampling and blur rejection (paper §3.1).

The paper's "asynchronous process buffers the incoming image stream", estimates the
camera rate ``f_C = 1 / mean(Δt_C)``, samples at ``f_S = min(f_C, f_T + Δf)`` with the
tracking rate ``f_T`` fed back from the main loop, drops frames whose ``B_fft`` exceeds
a threshold and enqueues the rest. Here that is a thread between a live
:class:`~hclt_cli.io.sources.Source` and the loop, and the threshold is relative to the
stream (:class:`BlurGate`):

    source.frames() ─► rate gate (f_S) ─► blur gate (B_fft) ─► bounded queue ─► frames()

Every frame the source hands over is counted exactly once, so the counters add up::

    received = sampled + dropped_rate
    sampled  = delivered + dropped_blur + dropped_late + queued

Why each piece is the way it is:

* ``f_C`` is measured on the frames' capture times and device indices,
  ``(index_n − index_0) / (t_n − t_0)`` over the last ``rate_window`` frames received:
  that is ``1 / mean(Δt_C)`` over every camera interval in the window, including those
  of frames the grabber replaced, so a busy consumer does not make the camera look slow.
* Sampling keeps a fractional credit: each camera interval adds ``f_S / f_C`` and a frame
  is taken when the credit reaches 1. The share taken is then exactly ``f_S / f_C``,
  evenly spread and free of timing jitter; a rule on wall-clock gaps would round
  ``f_S = 20`` on a 30 fps camera down to every other frame.
* Before the loop reports a rate, every frame passes (``f_S = f_C``).
* Blur is measured only on sampled frames (the paper's order), so its cost follows
  ``f_S``, not the camera.
* A frame is blurred when its ``B_fft`` exceeds ``blur_ratio`` times the median of the
  last ``blur_window`` frames kept, not a fixed value: ``B_fft`` depends on the scene
  more than on blur (:mod:`hclt_cli.io.blur`), and a stream's scene changes slowly
  while blur comes and goes from one frame to the next. Details at :class:`BlurGate`.
* When the queue is full the *oldest* frame goes (``dropped_late``): the loop must work on
  what the camera sees now, and ``Δf`` keeps such drops rare. Under a modelled clock
  (:mod:`hclt_cli.io.clock`) the sampler waits for room instead, as nothing may then be
  lost to the machine's speed.
"""

from __future__ import annotations

import math
import statistics
import threading
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from hclt_cli.io.blur import blur_metric
from hclt_cli.io.sources import RealtimeReplay, Source, SourceFrame
from hclt_cli.params import SamplerParams

__all__ = ["COUNTERS", "BlurGate", "RealtimeReplay", "SampleInfo", "Sampler"]
"""``RealtimeReplay`` lives in :mod:`~hclt_cli.io.sources` and is offered here too: it is
what puts a file in front of the sampler (``--realtime``)."""

COUNTERS = ("received", "sampled", "dropped_rate", "dropped_blur", "dropped_late", "delivered")


@dataclass(frozen=True, slots=True)
class SampleInfo:
    """What the sampler knew when it passed a frame on, for the per-frame logs.

    ``blur_reference`` is the median ``B_fft`` the frame was judged against (None while
    the blur rule warms up). ``f_c`` and ``f_s`` are None while unknown (fewer than two
    frames seen; no tracking rate reported yet, so every frame passes).
    """

    blur: float
    blur_reference: float | None
    f_c: float | None
    f_s: float | None


class BlurGate:
    """The sampler's blur decision, one sampled frame at a time, on its own so that it can
    be run on recorded frames (``tests/test_blur.py``).

    A frame is dropped as blurred when

    * its ``B_fft`` exceeds ``blur_ratio`` × the median ``B_fft`` of the last
      ``blur_window`` frames kept, once ``blur_warmup`` frames have been kept; or
    * its ``B_fft`` exceeds ``blur_threshold`` (an absolute ceiling, off at 1.0).

    Why it is built this way:

    * **Only kept frames enter the window.** A dropped frame is one the rule already
      judged blurred; letting it in would raise the median it is judged by, and a burst
      of blur would then let its own later frames through. With kept frames only, the
      median moves with the scene and not with the blur.
    * **A lasting change is accepted after ``blur_window`` drops in a row.** Kept-only
      has one failure: a view that turns permanently less detailed (the camera pans to
      the sky, refocuses, zooms in on a plain surface) would have every frame dropped
      for ever, and the tracker would starve. After ``blur_window`` frames dropped in a
      row by the ratio, those frames become the window: the next frame is judged
      against the new view. Real blur (fast motion, a shaken camera) usually lasts a few
      frames, fewer than that.
    * **Warm-up: the ratio drops nothing until ``blur_warmup`` frames are kept**; until
      then only the ceiling applies. A median of one or two frames says little about the
      scene. A median of 5 is still a sharp frame's when 2 of the 5 are blurred; and if a
      stream starts blurred, its sharper frames always pass (they score lower), fill the
      window and bring the median down to theirs.
    * **The absolute ceiling drops frames without touching the window or the run of
      drops**: it is for frames that are never right (a covered lens), not for a view
      the stream should get used to.
    """

    def __init__(self, params: SamplerParams = SamplerParams()) -> None:
        self.params = params
        self._kept: deque[float] = deque(maxlen=params.blur_window)
        self._run: list[float] = []  # B_fft of the frames dropped by the ratio in a row

    @property
    def reference(self) -> float | None:
        """The median the next frame is judged against; None during warm-up."""
        if len(self._kept) < min(self.params.blur_warmup, self.params.blur_window):
            return None
        return statistics.median(self._kept)

    def measure(self, image: np.ndarray) -> float:
        """``B_fft`` of a frame with the sampler's settings."""
        return blur_metric(image, self.params.blur_size, self.params.blur_radius)

    def admit(self, blur: float) -> bool:
        """Judge a frame of ``B_fft`` ``blur``: True keeps it. Updates the window."""
        params = self.params
        if blur > params.blur_threshold:
            return False
        reference = self.reference
        if reference is not None and blur > params.blur_ratio * reference:
            self._run.append(blur)
            if len(self._run) >= params.blur_window:  # the view has changed: adopt it
                self._kept.clear()
                self._kept.extend(self._run)
                self._run.clear()
            return False
        self._run.clear()
        self._kept.append(blur)
        return True


class Sampler(Source):
    """Sample a live source at ``f_S = min(f_C, f_T + Δf)``, drop blurred frames, and
    hand the rest to the loop through a bounded queue. It is itself a :class:`Source`
    (kind, description and rates are the source's), so the loop reads either the same
    way. ``last`` describes the frame :meth:`frames` yielded most recently. It keeps the
    source's clock (:attr:`Source.clock`).
    """

    live = True

    def __init__(self, source: Source, params: SamplerParams = SamplerParams()) -> None:
        if not source.live:
            raise ValueError(f"{source.description} is not live; wrap it in RealtimeReplay")
        super().__init__(source.clock)
        self.source = source
        self.params = params
        self.kind = source.kind
        self.description = source.description
        self.fps = source.fps
        self.frame_count = source.frame_count
        self.counters = dict.fromkeys(COUNTERS, 0)
        self.last: SampleInfo | None = None
        self._f_t: float | None = None
        self._f_c: float | None = None
        self._window: deque[tuple[int, float]] = deque(maxlen=params.rate_window + 1)
        self._credit = 1.0
        self._blur = BlurGate(params)
        self._queue: deque[tuple[SourceFrame, SampleInfo]] = deque()
        self._ready = threading.Condition()
        self._finished = False
        self._error: Exception | None = None
        self._lost_at_start: int | None = None
        self._thread = threading.Thread(target=self._run, name="hclt-sampler", daemon=True)

    # -- feedback and state -------------------------------------------------------------

    def report_tracking_rate(self, fps: float) -> None:
        """Feed back ``f_T``, the rate the loop is tracking at (frames per second)."""
        if not fps > 0:
            raise ValueError(f"tracking rate must be > 0, got {fps}")
        self._f_t = fps

    @property
    def f_c(self) -> float | None:
        """The camera rate estimate, frames per second."""
        return self._f_c

    @property
    def f_s(self) -> float | None:
        """The sampling rate in force: ``min(f_C, f_T + Δf)``; None = every frame."""
        if self._f_t is None or self._f_c is None:
            return None
        return min(self._f_c, self._f_t + self.params.delta_f)

    # -- the sampler thread -------------------------------------------------------------

    def _run(self) -> None:
        try:
            for frame in self.source.frames():
                if self._stop.is_set():
                    break
                self._take(frame)
        except Exception as err:  # handed to the consumer, which re-raises it
            self._error = err
        with self._ready:
            self._finished = True
            self._ready.notify_all()

    def _take(self, frame: SourceFrame) -> None:
        counters = self.counters
        counters["received"] += 1
        gap = max(frame.index - self._window[-1][0], 1) if self._window else 1
        self._window.append((frame.index, frame.timestamp))
        self._f_c = _rate(self._window)
        f_s = self.f_s
        if f_s is not None and self._f_c:
            # Capped, so that a long gap (frames the grabber replaced) does not release a
            # burst of frames afterwards.
            self._credit = min(self._credit + gap * f_s / self._f_c, 1.0 + f_s / self._f_c)
            if self._credit < 1.0 - 1e-9:
                counters["dropped_rate"] += 1
                return
            self._credit -= 1.0
        counters["sampled"] += 1
        blur = self._blur.measure(frame.image)
        reference = self._blur.reference
        if not self._blur.admit(blur):
            counters["dropped_blur"] += 1
            return
        info = SampleInfo(blur, reference, self._f_c, f_s)
        with self._ready:
            if self.clock.modelled:
                self._ready.wait_for(lambda: len(self._queue) < self.params.queue_size or self._stop.is_set())
            if len(self._queue) >= self.params.queue_size:
                self._queue.popleft()
                counters["dropped_late"] += 1
            self._queue.append((frame, info))
            self._ready.notify_all()

    # -- the consumer side --------------------------------------------------------------

    @property
    def queued(self) -> int:
        """Frames waiting in the queue (the last term of the counters' balance)."""
        return len(self._queue)

    def tracking_started(self) -> None:
        """The loop is ready for its second frame. Frames lost before this (while the
        models loaded and the tracker initialised on the first frame) are lost to the
        start-up, not to a tracker too slow for the stream: :meth:`report` counts them
        apart."""
        self._lost_at_start = self._lost_to_speed()

    def _lost_to_speed(self) -> int:
        """Frames dropped by the rate rule, as late from the queue, or overwritten in the
        grabber before the sampler read them (blurred frames do not count: they are
        dropped whatever the speed)."""
        return (self.counters["dropped_rate"] + self.counters["dropped_late"]
                + int(self.source.counters.get("overwritten", 0)))

    def report(self) -> dict[str, int | float | bool | None]:
        """For the run report: the sampler's counters and ``queued``, the grabber's
        (``grabbed``, ``overwritten``, ``reconnects``), the last ``f_c``, ``f_s``,
        ``lost_at_start`` (frames lost to speed before :meth:`tracking_started`; None if
        it never was) and ``kept_up``: whether the tracker kept up with the stream once
        it was tracking — no frame lost to speed after that."""
        out: dict[str, int | float | bool | None] = {**self.counters, "queued": self.queued}
        out.update((k, v) for k, v in self.source.counters.items() if k != "delivered")
        out.update(f_c=self.f_c, f_s=self.f_s, lost_at_start=self._lost_at_start)
        out["kept_up"] = self._lost_to_speed() - (self._lost_at_start or 0) == 0
        return out

    def frames(self) -> Iterator[SourceFrame]:
        """Sampled, sharp, recent frames; ends when the source does (its ``end_reason``
        becomes this one's) or on :meth:`stop`. Frames still queued when the source ends
        are handed out first."""
        self._start_once()
        self._thread.start()
        while True:
            with self._ready:
                self._ready.wait_for(lambda: self._queue or self._finished or self._stop.is_set())
                if self._stop.is_set() or not self._queue:
                    break
                frame, self.last = self._queue.popleft()
                self.counters["delivered"] += 1
                self._ready.notify_all()  # a sampler waiting for room (modelled clock)
            yield frame
        self._thread.join(timeout=0 if self._stop.is_set() else None)
        if self._error is not None:
            raise self._error
        self.end_reason = "stopped" if self._stop.is_set() else self.source.end_reason

    def stop(self) -> None:
        super().stop()
        self.source.stop()
        with self._ready:
            self._ready.notify_all()

    def close(self) -> None:
        self.stop()
        self.source.close()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)


def _rate(window: deque[tuple[int, float]]) -> float | None:
    """Frames per second over a window of (device index, capture time) pairs."""
    if len(window) < 2:
        return None
    (i0, t0), (i1, t1) = window[0], window[-1]
    span = t1 - t0
    return (i1 - i0) / span if span > 0 and math.isfinite(span) else None
