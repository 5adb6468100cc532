"""One run of a tracker over a source: source → sampler → tracker → sinks → report.

``hclt track``, ``hclt profile`` and the library's :func:`hclt_cli.api.track` each turn
what they were asked into a :class:`RunPlan` and iterate a :class:`Run` of it; they
parse and present, and this module does the rest, so the three cannot wire a run
differently. What one of them needs beyond the shared run (a selection page, a Ctrl-C
handler, ``hclt profile``'s stage clocks) it adds through :class:`RunHooks`.

The order is the one a live source needs: the source is opened and the RD's networks
loaded before any frame streams (a camera's frames keep coming from its first one on,
and loading takes about a second, after which the target is no longer where the first
frame's box says), then the frames start, the tracker starts on the first one, and every
later frame is tracked and written until the input ends, the plan's frame limit is
reached or the run is stopped. Live input (or a real-time replay) goes through the
sampler, which is told when tracking starts and fed the smoothed tracking rate.
Whatever ends the run, every sink is closed and the end is recorded.

The live input reads :data:`~hclt_cli.io.clock.SYSTEM_CLOCK` as this module names it; a
test that must not depend on the machine's load puts a clock of its own in its place.
"""

from __future__ import annotations

import itertools
import tempfile
import threading
import time
from collections.abc import Generator, Iterator, Sequence
from contextlib import AbstractContextManager, ExitStack, closing, nullcontext, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from hclt_cli.device.here import runtime_for_here
from hclt_cli.errors import InputError, first_line
from hclt_cli.geometry import Box
from hclt_cli.io import stage_trace
from hclt_cli.io.clock import SYSTEM_CLOCK
from hclt_cli.io.earlier_files import EarlierFiles
from hclt_cli.io.fps_report import RecordSummary, TargetsSummary, build_report
from hclt_cli.io.frames import check_boxes, start_frames
from hclt_cli.io.json_out import write_json
from hclt_cli.io.mcap_images import McapImages, parse_mcap_images
from hclt_cli.io.outputs import close_all, open_outputs, output_files
from hclt_cli.io.path_guard import Named, refuse_collisions
from hclt_cli.io.sink import Sink
from hclt_cli.io.sink_thread import SinkThread
from hclt_cli.io.sources import END_OF_INPUT, Source, SourceFrame, files_read, open_source
from hclt_cli.io.video_sink import AnnotatedVideoSink
from hclt_cli.loop.multi import MultiTargetLoop
from hclt_cli.loop.record import FrameRecord
from hclt_cli.loop.targets import FrameTargets
from hclt_cli.params import HCLTParams, at_frame_rate, search_inline
from hclt_cli.pipeline import track_frames
from hclt_cli.run_stats import RunStats
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.trackers import HYBRID_PREFIX, TrackerBuilder
from hclt_cli.tracking import Stepper, Tracker, TrackResult

Record = FrameRecord | FrameTargets | TrackResult
"""What a run yields for each frame: a hybrid's record, several targets' records
together, or a plain tracker's result."""
Tracked = tuple[np.ndarray, Record]
"""One frame of a run: its image and its record."""


@dataclass(frozen=True)
class Outputs:
    """What a run writes (:func:`hclt_cli.io.outputs.open_outputs`): ``track.csv`` always,
    the annotated video unless ``video`` is off, the MCAP log at ``mcap``, the live view
    on ``live``. ``folder`` None writes into a temporary folder, removed after the run
    (for a live view alone, or a profile that only times the writing). ``report`` writes
    ``report.json`` beside the rest."""

    folder: Path | None
    video: bool = True
    mcap: Path | None = None
    images: McapImages = field(default_factory=lambda: parse_mcap_images(None))
    threads: bool = True
    """Each sink on a thread of its own (:mod:`hclt_cli.io.sink_thread`)."""
    video_codec: str = "auto"
    live: tuple[str, int] | None = None
    report: bool = False

    def files(self) -> tuple[list[Named], list[Named]]:
        """``(written, removed)`` in :attr:`folder`, for
        :func:`~hclt_cli.io.path_guard.refuse_collisions` (none without a folder)."""
        if self.folder is None:
            return [], []
        written, removed = output_files(self.folder, not self.video, self.mcap)
        if self.report:
            written.append(("the report", self.folder / "report.json"))
        return written, removed


@dataclass(frozen=True)
class RunPlan:
    """What to run: the caller's parsed request."""

    source: str
    """What ``hclt track`` takes: a video, an image folder, a camera, a stream URL."""
    params: HCLTParams
    """The profile's parameters with the user's values."""
    builder: TrackerBuilder
    profile: str
    """The profile's name, as the outputs record it."""
    boxes: Sequence[Box] = ()
    """The targets' boxes on the first frame (none when :meth:`RunHooks.choose` gives them)."""
    explicit: frozenset[str] = frozenset()
    """The parameters the profile or the user set, which live input leaves alone."""
    chosen: frozenset[str] = frozenset()
    """Of :attr:`explicit`, those the user set: live input replaces the profile's target
    rate by the source's, never the user's."""
    tracker: str | None = None
    """A tracker's command-line name: None or ``hclt:...`` runs the hybrid on
    :attr:`params` (named so, if given), anything else that plain tracker."""
    several: bool | None = None
    """Run the multi-target loop (:mod:`hclt_cli.loop.multi`); None: with more than one box."""
    runtime: RuntimeConfig | None = None
    """The inference budget; None: the profile's, as it can run here (:mod:`hclt_cli.device.here`)."""
    outputs: Outputs | None = None
    realtime: bool = False
    """Replay a file at its own rate through the sampler, as if it were live."""
    read_ahead: bool = True
    """Decode a file on a reader thread (:mod:`hclt_cli.io.read_ahead`)."""
    limit: int | None = None
    """Frames to track after the init frame, at most."""
    limit_text: str = "the frame limit"
    """How the end reason names :attr:`limit`: ``--max-frames 300``."""
    every_value: bool = False
    """Keep every frame's timings (:meth:`RunStats.keeping_every_value`), for a profile."""

    def refuse_collisions(self, read: Sequence[Named] = (), written: Sequence[Named] = ()) -> None:
        """An :class:`InputError` if an output would overwrite an input or two outputs are
        one file: the source and ``read``, the run's outputs and ``written`` (the caller's
        own files). Call it before anything slow starts."""
        outputs, removed = self.outputs.files() if self.outputs is not None else ([], [])
        refuse_collisions([*files_read(self.source), *read], [*outputs, *written], removed)


class Stopper(Protocol):
    """How a run is asked to stop (:class:`hclt_cli.cli.signals.GracefulStop` on the
    command line): ``event`` ends it after the current frame, ``deferred`` keeps an
    abort from splitting one frame's writes, ``hold`` refuses aborts once the outputs are
    being completed, ``cause`` names what stopped it."""

    event: threading.Event
    cause: str | None

    def deferred(self) -> AbstractContextManager[object]: ...

    def hold(self) -> None: ...

    def __enter__(self) -> Stopper: ...

    def __exit__(self, *exc: object) -> None: ...


class NoSignals:
    """A stopper that only the run's reader stops (by leaving the loop): the library's."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.cause: str | None = None

    def deferred(self) -> AbstractContextManager[object]:
        return nullcontext()

    def hold(self) -> None:
        """Nothing aborts a run without signals."""

    def __enter__(self) -> NoSignals:
        return self

    def __exit__(self, *exc: object) -> None:
        """No handler to restore."""


class RunHooks:
    """What a caller adds to the shared run; each default adds nothing."""

    def opened(self, run: Run, note: str | None) -> None:
        """The source is open and :attr:`Run.params` final; ``note`` says why the runtime
        differs from the profile's here (no NPU), or is None."""

    def choose(self, run: Run, first: SourceFrame, frames: Iterator[SourceFrame]) -> tuple[SourceFrame, list[Box]]:
        """The frame to start on and the targets' boxes there: the plan's boxes on the
        first frame, unless a caller asks the user (``hclt track --select``, which may
        take a newer frame of a live source from ``frames``)."""
        if not run.plan.boxes:
            raise InputError("a run needs at least one target box")
        return first, list(run.plan.boxes)

    def stopper(self, run: Run) -> Stopper:
        """What stops the run besides the end of its input; entered before the sinks open,
        so it is still in force while they close."""
        return NoSignals()

    def sinks(self, run: Run, sinks: list[Sink[Any]]) -> list[Sink[Any]]:
        """The sinks the run writes, from those the plan opened (``hclt profile`` times the
        video's drawing)."""
        return sinks

    def ready(self, run: Run) -> None:
        """The sinks are open and the tracker built; the init frame comes next."""

    def stepper(self, run: Run, tracker: Any) -> Stepper[Any]:
        """What steps each frame after the init one (``hclt profile`` times the detectors)."""
        return tracker

    def report(self, run: Run) -> dict[str, Any]:
        """What the caller adds to ``report.json``, once the end is known."""
        return {}


class RateFeedback:
    """The tracking rate ``f_T`` the sampler is fed: the inverse of the step times'
    exponential moving average (weight 0.1 on the newest), so one slow step (a recovery
    search, a template update) does not halve the sampling rate for the next frame."""

    SMOOTHING = 0.1

    def __init__(self) -> None:
        self.step_s: float | None = None
        """The smoothed step time; None before the first step."""

    def observe(self, step_s: float) -> None:
        self.step_s = step_s if self.step_s is None else (1 - self.SMOOTHING) * self.step_s + self.SMOOTHING * step_s

    @property
    def fps(self) -> float | None:
        """``f_T``, frames per second; None before a step that took any time."""
        return 1.0 / self.step_s if self.step_s else None


class Run:
    """One run of :attr:`plan`: iterate it for each frame's image and record (the init
    frame's first), then read how it went. The iteration is the run; leaving it early
    stops the run and completes every output."""

    def __init__(self, plan: RunPlan, hooks: RunHooks | None = None) -> None:
        self.plan = plan
        self.hooks = hooks or RunHooks()
        self.params = plan.params
        """The parameters as run: live input turns camera motion on and the measured clock."""
        self.limit, self.limit_text = plan.limit, plan.limit_text
        """The frame limit in force: the plan's, or one a hook sets once the source is open."""
        self.stats = RunStats.keeping_every_value() if plan.every_value else RunStats()
        self.feedback = RateFeedback()
        self.source: Source | None = None
        self.sampler: Any = None
        """The sampler in front of live input (:class:`hclt_cli.io.sampler.Sampler`), or None."""
        self.runtime: RuntimeConfig | None = None
        self.rd_runtime: RuntimeConfig | None = None
        """What the hybrid's RD runs on: :attr:`runtime`, or a multi-target group's."""
        self.tracker: Any = None
        self.boxes: list[Box] = []
        self.sinks: list[Sink[Any]] = []
        self.replaced: list[Path] = []
        """The files of before that the outputs replace or remove (an earlier run's in the
        same folder, an existing file an output was named for), once the sinks are open."""
        self._earlier: EarlierFiles | None = None
        """Those files, set aside until the first frame is written (None after)."""
        self.stopper: Stopper | None = None
        self.summary: RecordSummary | TargetsSummary | None = None
        """Running totals of a hybrid's records (None for a plain tracker)."""
        self.report: dict[str, Any] | None = None
        """The run's report, once it ended (None for a plain tracker)."""
        self._started = False

    @property
    def several(self) -> bool:
        return self._several_with(self.boxes)

    def _several_with(self, boxes: Sequence[Box]) -> bool:
        """Whether the run follows several targets, given ``boxes``: the plan's word, or
        more than one box."""
        return self.plan.several if self.plan.several is not None else len(boxes) > 1

    @property
    def hybrid(self) -> bool:
        return self.plan.tracker is None or self.plan.tracker.startswith(HYBRID_PREFIX)

    def __iter__(self) -> Generator[Tracked, None, None]:
        if self._started:
            raise RuntimeError("a run runs once")
        self._started = True
        stage_trace.reset()
        plan, hooks = self.plan, self.hooks
        with ExitStack() as stack:
            src = self.source = stack.enter_context(
                open_source(plan.source, params=plan.params.sampler, clock=SYSTEM_CLOCK))
            live = src.live or plan.realtime
            self.params = (live_params(plan.params, plan.explicit, plan.chosen, src.fps) if live
                           else file_params(plan.params, plan.explicit))
            note = None
            if plan.runtime is not None:
                self.runtime = plan.runtime
            else:
                self.runtime, note = runtime_for_here(self.params)
            self.runtime.apply_opencv()
            hooks.opened(self, note)
            rd = None
            if self.hybrid:
                # before the boxes are chosen (none given: RunHooks.choose may give one or several)
                self.rd_runtime = self._rd_runtime(self._several_with(plan.boxes))
                rd = plan.builder.rd(self.params, self.rd_runtime)
            plain = None if self.hybrid else plan.builder.build(plan.tracker or "", self.runtime)
            if plain is not None:
                stack.callback(getattr(plain, "close", lambda: None))
            frames, self.sampler, first = start_frames(stack, plan.source, src, self.params.sampler, plan.realtime,
                                                       read_ahead=plan.read_ahead)
            first, self.boxes = hooks.choose(self, first, frames)
            check_boxes(self.boxes, first.image, self.params.runtime.input_scale if self.hybrid else 1.0)
            tracker = self.tracker = self._tracker(rd, plain)
            if plain is None:
                self.summary = TargetsSummary(len(self.boxes)) if self.several else RecordSummary()
            stack.callback(tracker.close)
            stopper = self.stopper = stack.enter_context(hooks.stopper(self))
            self.sinks = hooks.sinks(self, self._open_sinks(stack, src, live))
            for sink in self.sinks:
                stack.callback(sink.close)
            stack.callback(stopper.hold)  # the sinks close unaborted even if init fails
            hooks.ready(self)
            init = tracker.init(first.image, self.boxes if self.several else self.boxes[0], first.index,
                                first.timestamp)
            for sink in self.sinks:
                sink.write(first.image, init)
            if self._earlier is not None:  # the run has started: what it replaces is gone
                self._earlier.discard()
                self._earlier = None
            yield first.image, init
            yield from self._track(frames, hooks.stepper(self, tracker))

    def _track(self, frames: Iterator[SourceFrame], stepper: Stepper[Any]) -> Iterator[Tracked]:
        """Every frame after the init one, then the end: the sinks closed, the end reason
        and the report recorded, whatever ended the run."""
        assert self.stopper is not None
        stats, stopper = self.stats, self.stopper
        if self.sampler is not None:
            self.sampler.tracking_started()
        limited = itertools.islice(frames, self.limit)
        try:
            # closed here, not when collected: its finally fills the run's wall and CPU time
            with closing(track_frames(limited, stepper, self.sinks, stats, stop=stopper.event,
                                      whole=stopper.deferred)) as loop:
                for item, record in loop:
                    self._observe(record)
                    yield item.image, record
        except GeneratorExit:
            stats.end_reason = "stopped"
            raise
        except KeyboardInterrupt:
            stats.end_reason = "interrupted (Ctrl-C pressed twice)"
            raise
        except Exception as err:
            # The outputs are closed and kept, but must not pass for a finished run.
            stats.end_reason = f"failed after {stats.frames + 1} frames: {first_line(err)}"
            raise
        finally:
            self._end(stopper)

    def _observe(self, record: Record) -> None:
        """Count the record and feed the sampler the tracking rate."""
        if self.summary is not None:
            self.summary.add(record)  # type: ignore[arg-type]  # the summary of this run's record type
        self.feedback.observe(step_seconds(record))
        fps = self.feedback.fps
        if self.sampler is not None and fps is not None:
            self.sampler.report_tracking_rate(fps)

    def _end(self, stopper: Stopper) -> None:
        """Close the sinks (what they still had queued is part of the run's time), record
        why the run ended, write the report; raise a sink's error unless the run is
        already failing for another reason."""
        stats = self.stats
        stopper.hold()
        drain_start, drain_cpu = time.perf_counter(), time.process_time()
        sink_error = close_all(self.sinks)  # before the report, which counts what they wrote
        stats.wall_s += time.perf_counter() - drain_start
        stats.cpu_s += time.process_time() - drain_cpu
        failing = stats.end_reason.startswith(("failed", "interrupted"))  # and propagating
        if sink_error is not None and not failing:
            stats.end_reason = f"failed after {stats.frames + 1} frames: {first_line(sink_error)}"
        stats.end_reason = self._end_reason(stopper)
        if self.summary is not None:
            self.report = self._report()
            outputs = self.plan.outputs
            if outputs is not None and outputs.report and outputs.folder is not None:
                write_json(outputs.folder / "report.json", self.report)
        if sink_error is not None and not failing:
            raise sink_error

    def _end_reason(self, stopper: Stopper) -> str:
        reason = self.stats.end_reason
        if reason == "stopped":
            return f"stopped by {stopper.cause}" if stopper.cause else "stopped"
        if reason:
            return reason
        if self.limit is not None and self.stats.frames >= self.limit:
            return f"{self.limit_text} reached"
        assert self.source is not None
        return self.source.end_reason or END_OF_INPUT

    def _report(self) -> dict[str, Any]:
        """The run's ``report.json``: the FPS report (:mod:`hclt_cli.io.fps_report`), with
        what was written where, the clock, the sampler's counters and each target's
        figures, and what the caller adds."""
        assert self.source is not None and self.summary is not None
        extra: dict[str, Any] = {"output": {s.name: str(getattr(s, "path", "")) for s in self.sinks},
                                 "replaced": [str(p) for p in self.replaced],
                                 "video_codec": next((_codec(s) for s in self.sinks if s.name == "video"), None),
                                 "clock": self.tracker.clock.describe()}
        if self.sampler is not None:
            extra["sampler"] = self.sampler.report()
        extra.update(self.hooks.report(self))
        threaded = {s.name: s.report() for s in self.sinks if isinstance(s, SinkThread)}
        if threaded:
            extra["sinks"] = threaded
        trace = stage_trace.report()
        if trace is not None:
            extra["trace"] = trace
        summary = self.summary
        if isinstance(summary, TargetsSummary):
            extra.update(summary.report(self.boxes, self.stats.frames))
            if isinstance(self.tracker, MultiTargetLoop):
                extra["frames_targets_stepped_at_once"] = self.tracker.frames_together
                extra["target_threads"] = self.tracker.threads
                assert self.rd_runtime is not None  # a hybrid's
                extra["rd_intra_op_threads"] = self.rd_runtime.intra_op_threads
            summary = summary.total
        return build_report(self.stats, summary, source=self.source.description, profile=self.plan.profile,
                            params=self.params.as_dict(), extra=extra, init_frames=1)

    def _rd_runtime(self, several: bool) -> RuntimeConfig:
        """The runtime the RD runs on: a multi-target group's (:meth:`TrackerBuilder.group_runtime`)
        for several targets."""
        assert self.runtime is not None
        return self.plan.builder.group_runtime(self.params, self.runtime) if several else self.runtime

    def _tracker(self, rd: Any, plain: Tracker | None) -> Any:
        """The tracker the plan names, its RD the one loaded before the source streamed
        (loaded again if the boxes chosen since make the run one of several targets and
        the group's RD runs on another runtime)."""
        assert self.runtime is not None
        builder = self.plan.builder
        if plain is not None:
            return PlainStepper(plain)
        if self.several:
            if self.rd_runtime != self._rd_runtime(True):
                self.rd_runtime = self._rd_runtime(True)
                rd = builder.rd(self.params, self.rd_runtime)
            return builder.multi(self.params, self.runtime, len(self.boxes), rd=rd)
        return builder.hybrid(self.params, self.runtime, self.plan.tracker, rd=rd)

    def _open_sinks(self, stack: ExitStack, src: Source, live: bool) -> list[Sink[Any]]:
        outputs = self.plan.outputs
        if outputs is None:
            return []
        folder = outputs.folder
        if folder is None:
            folder = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="hclt-")))
        new_folder = not folder.exists()
        earlier_report = folder / "report.json" if outputs.report and (folder / "report.json").is_file() else None
        sinks, earlier = open_outputs(folder, src.fps, not outputs.video, outputs.mcap, outputs.images, self.params,
                                      self.plan.profile, src.description, threads=outputs.threads, drop_frames=live,
                                      video_codec=outputs.video_codec, live=outputs.live, several=self.several)
        self._earlier = earlier
        self.replaced = earlier.paths + ([earlier_report] if earlier_report is not None else [])
        # Runs after the sinks have closed (the stack unwinds in reverse): a run that fails
        # before its first frame is written leaves the folder as it found it.
        stack.callback(self._unless_started, folder, new_folder)
        return sinks

    def _unless_started(self, folder: Path, new_folder: bool) -> None:
        """The run ended before its first frame was written: the files its sinks made
        removed, the ones of before put back (an earlier report, never set aside, stays),
        and ``folder`` removed if the run made it and that leaves it empty."""
        if self._earlier is None:
            return
        outputs = self.plan.outputs
        assert outputs is not None
        for _, path in output_files(folder, not outputs.video, outputs.mcap)[0]:
            if path not in self._earlier.paths and not path.is_symlink():  # a link the user made stays
                with suppress(OSError):
                    path.unlink(missing_ok=True)
        self._earlier.restore()
        self._earlier, self.replaced = None, []
        if new_folder:
            with suppress(OSError):  # not empty: something else wrote there meanwhile
                folder.rmdir()


class PlainStepper:
    """A tracker that is not a hybrid, driven as a run drives the hybrid: ``init`` answers
    with the box it was given, ``step`` with the tracker's :class:`TrackResult`."""

    def __init__(self, tracker: Tracker) -> None:
        self.tracker = tracker

    def init(self, frame: np.ndarray, box: Box, frame_index: int = 0, timestamp: float = 0.0) -> TrackResult:
        self.tracker.init(frame, box)
        return TrackResult(box, 1.0, 0.0)

    def step(self, frame: np.ndarray, frame_index: int | None = None, timestamp: float = 0.0) -> TrackResult:
        return self.tracker.track(frame)

    def close(self) -> None:
        """The tracker is closed with the run's other parts."""


def live_params(params: HCLTParams, explicit: frozenset[str], chosen: frozenset[str] = frozenset(),
                fps: float | None = None) -> HCLTParams:
    """``params`` for live input (or a real-time replay) at ``fps`` frames per second
    (None or 0: the source does not say).

    Camera-motion compensation goes on unless the profile or the user set it
    (``explicit``): a live camera moves, a dataset's frames carry no camera motion the
    paper compensates. The ``auto`` scheduling clock becomes the measured one: live, the
    tracker must keep up with the frames it really gets; a file tracked as fast as
    possible schedules on the modelled clock, so that it gives the same boxes on every
    machine load. The target rate becomes the source's, unless the user set it
    (``chosen``): it is the rate the tracker must keep up with.
    """
    params = params.with_values(at_frame_rate({}, fps, given=chosen))
    if not explicit & {"camera_motion", "observer.camera_motion"}:
        params = params.with_values({"observer.camera_motion": True})
    if params.switching.clock == "auto":
        params = params.with_values({"switching.clock": "measured"})
    return params


def file_params(params: HCLTParams, explicit: frozenset[str]) -> HCLTParams:
    """``params`` for a file tracked as fast as possible: the distracted search runs
    inline, each LOST frame's share of it inside the step, unless the profile or the user
    set ``recovery.worker`` (``explicit``). On its worker thread a search's RD calls land
    in whichever frame it finishes in, so the boxes would depend on the machine's load,
    which the modelled clock exists to prevent; a file does not have to keep up with
    anything, a camera does (:func:`live_params` keeps the worker)."""
    return params.with_values(search_inline({}, given=explicit))


def step_seconds(record: Record) -> float:
    """How long the tracker took for ``record``'s frame."""
    return record.time_s if isinstance(record, TrackResult) else record.t_step_ms / 1000.0


def _codec(sink: Sink[Any]) -> str:
    inner = sink.sink if isinstance(sink, SinkThread) else sink
    return inner.codec if isinstance(inner, AnnotatedVideoSink) else "?"
