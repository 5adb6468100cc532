"""hclt as a Python library: build a tracker, start it on a box, feed it frames.

    from hclt_cli import HybridTracker
    from hclt_cli.params import SwitchingParams

    with HybridTracker(rd="vittrack", params=SwitchingParams(rd_budget=0.5)) as tracker:
        tracker.init(first_frame, (x, y, w, h))
        for frame in frames:
            result = tracker.update(frame)   # result.box, result.score, result.lost, result.record
        tracker.init(other_frame, other_box)  # a new target, on the networks already loaded

    from hclt_cli import track

    for result in track("video.mp4", (x, y, w, h), out="runs/video"):  # source, loop and outputs
        ...

Trackers are named as on the command line (``hclt eval --list``); parameters are given as
objects (an :class:`~hclt_cli.params.HCLTParams` or one of its groups, made and checked
in Python) or by name as in ``hclt params``, over a device profile: ``HybridTracker()`` is
exactly what ``hclt track`` runs at the ``pc`` profile. Every tracker answers with one
type, :class:`~hclt_cli.tracking.TrackResult`. Nothing here prints, opens an output file
or reads the terminal; bad names, boxes or values raise
:class:`hclt_cli.errors.HcltError` subclasses whose message is one line.
"""

from __future__ import annotations

import numbers
import threading
import weakref
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np

from hclt_cli.detectors.base import Frame
from hclt_cli.device.here import runtime_for_here
from hclt_cli.errors import ConfigError, InputError
from hclt_cli.geometry import Box, box_from_values
from hclt_cli.io.frames import check_boxes, check_init_box
from hclt_cli.io.sources import check_names_something
from hclt_cli.loop.multi import MultiTargetLoop
from hclt_cli.loop.record import FrameRecord
from hclt_cli.loop.targets import FrameTargets
from hclt_cli.loop.tracker import HCLTracker
from hclt_cli.params import HCLTParams, ParamsLike, load_profile, param_values
from hclt_cli.runner import Outputs, Run, RunPlan
from hclt_cli.trackers import HYBRID_PREFIX, Tracker, TrackerBuilder, parse_hybrid_name
from hclt_cli.tracking import TrackResult

BoxLike = Box | Sequence[float]
"""A :class:`Box` or any ``(x, y, w, h)`` sequence: top-left corner and size, pixels."""


def as_box(box: BoxLike) -> Box:
    """``box`` as a :class:`Box`; four finite numbers with a positive width and height.
    Text, bytes, mappings and truth values are refused, not read digit by digit or key by
    key (``"5555"`` is no box of 5 × 5 at (5, 5))."""
    if isinstance(box, Box):
        values: list[Any] = list(box.as_tuple())
    else:
        values = _items(box, f"box {box!r}: give a Box or four numbers (x, y, w, h)")
        if any(isinstance(v, (bool, np.bool_)) for v in values):
            raise InputError(f"box {box!r}: give a Box or four numbers (x, y, w, h), not truth values")
    try:
        checked = box_from_values(values, repr(box))
    except ValueError as err:
        raise InputError(f"box: {err}") from None
    if checked.w <= 0 or checked.h <= 0:
        raise InputError(f"box {box!r}: width and height must be positive")
    return checked


def target_boxes(boxes: Sequence[BoxLike], who: str) -> list[Box]:
    """One box per target, as :meth:`MultiTracker.init` and :func:`track_targets` take
    them; a single box (a Box, or four numbers) is refused with a word on how to give one."""
    if isinstance(boxes, Box):
        raise InputError(f"{who} takes a list of boxes, one per target, got {boxes!r}")
    items = _items(boxes, f"{who} takes a list of boxes, one per target, got {boxes!r}")
    if items and all(isinstance(v, numbers.Real) for v in items):
        raise InputError(f"{who} takes a list of boxes, one per target; for one target give [box], got {boxes!r}")
    return [as_box(box) for box in items]


def _items(value: Any, refusal: str) -> list[Any]:
    """The items of a sequence the caller gave (a list, a tuple, an array, a tensor); an
    :class:`InputError` saying ``refusal`` for text, bytes, a mapping or anything not
    iterable, whose items are characters, byte values or keys."""
    if isinstance(value, (str, bytes, bytearray, Mapping)) or not hasattr(value, "__iter__"):
        raise InputError(refusal)
    try:
        return list(value)
    except TypeError:  # iterable in name only: a 0-d array
        raise InputError(refusal) from None


def _path(value: Path | str | None, what: str) -> Path | None:
    """``value`` as a path (None or '' for none); anything else is a :class:`ConfigError`."""
    if value is None or value == "":
        return None
    if not isinstance(value, (str, Path)):
        raise ConfigError(f"{what} is a path (text or pathlib.Path), got {value!r}")
    return Path(value)


def checked_frame(frame: Any) -> Frame:
    """``frame`` if it is an image the detectors can read: a BGR ``uint8`` array of shape
    (H, W, 3), as OpenCV decodes it."""
    if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8 or frame.ndim != 3 \
            or frame.shape[2] != 3 or frame.size == 0:
        kind = f"{frame.dtype} array of shape {frame.shape}" if isinstance(frame, np.ndarray) else type(frame).__name__
        raise InputError(f"a frame must be a BGR (H, W, 3) uint8 image, got {kind}")
    return frame


Params = ParamsLike | Sequence[ParamsLike]
"""What ``params=`` takes: one :data:`~hclt_cli.params.ParamsLike` part or a list of them,
later parts over earlier (:func:`~hclt_cli.params.param_values`)."""


def hybrid_name(rd: str | None, device: str, params: Params | None = None) -> str:
    """``hclt:<rd>``; without ``rd``, the RD that ``params`` over the ``device`` profile name."""
    if rd is not None:
        return f"{HYBRID_PREFIX}{rd}"
    return f"{HYBRID_PREFIX}{load_profile(device).params(param_values(params)).runtime.rd}"


class _Sequence:
    """Where a handle is in its video: not started, started on frames of one size, or
    closed; and the lock that lets one thread at a time step it (two threads stepping one
    track would interleave its state). The first frame's size holds until the next
    :meth:`init`: a frame of another size is another video, whose boxes the track's
    state does not fit."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.size: tuple[int, int] | None = None
        self.closed = False
        self.lock = threading.RLock()

    def begin(self, image: np.ndarray) -> None:
        self.size, self.closed = (image.shape[1], image.shape[0]), False

    def end(self, *, closed: bool) -> None:
        self.size = None
        self.closed = self.closed or closed

    def check_next(self, image: np.ndarray) -> None:
        """An :class:`InputError` unless ``image`` may be the track's next frame."""
        if self.size is None:
            raise InputError(f"{self.name}: update() {'after close()' if self.closed else 'before init()'}; "
                             "init() starts a track")
        w, h = image.shape[1], image.shape[0]
        if (w, h) != self.size:
            raise InputError(f"{self.name}: a {w}x{h} frame in a track started on {self.size[0]}x{self.size[1]} "
                             "frames; init() again to track in frames of another size")


class _Closer:
    """What a handle's finalizer closes (not the handle itself, which it must not keep
    alive): a handle dropped without :meth:`close` still stops its worker threads. The
    collector may run on any thread, one of the tracker's own workers among them, which
    cannot join itself: off the main thread the close runs on a thread of its own. Not at
    interpreter exit (the workers are daemons, and a busy one would hold the exit up)."""

    def __init__(self, owner: object) -> None:
        self.target: Any = None
        weakref.finalize(owner, self).atexit = False

    def __call__(self) -> None:
        close = getattr(self.target, "close", None)
        if close is None:
            return
        if threading.current_thread() is threading.main_thread():
            close()
        else:
            threading.Thread(target=close, name="hclt-close", daemon=True).start()


class _Handle:
    """What :class:`TrackerHandle` and :class:`MultiTracker` share: one track at a time
    in frames of one size (:class:`_Sequence`), and the tracker that :meth:`close` — or
    collection, for a handle dropped unclosed (:class:`_Closer`) — stops: the subclass
    sets ``_closer.target``."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._sequence = _Sequence(name)
        self._closer = _Closer(self)

    def reset(self) -> None:
        """Forget the target(s): :meth:`update` waits for the next :meth:`init`, and the
        recovery workers stop (the next loss starts them again). The networks stay
        loaded."""
        with self._sequence.lock:
            self._stop(closed=False)

    def close(self) -> None:
        """:meth:`reset`, under the name ``with`` blocks and :func:`contextlib.closing`
        call: the worker threads are all a tracker holds beyond memory (idempotent); a
        later :meth:`init` starts again."""
        with self._sequence.lock:
            self._stop(closed=True)

    def _stop(self, *, closed: bool) -> None:
        close = getattr(self._closer.target, "close", None)
        if close is not None:
            close()
        self._sequence.end(closed=closed)

    def __reduce__(self) -> Any:
        raise TypeError(f"{self.name}: a tracker handle (its tracking state, its networks, its lock) is not "
                        "pickled or copied; make one in each process")

    def __enter__(self) -> Self:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 traceback: TracebackType | None) -> None:
        self.close()


class TrackerHandle(_Handle):
    """Any tracker hclt knows, by its command-line name: ``kcf``, ``lightfc``,
    ``vittrack``, ``cv2-nano``, ``hclt:vittrack[quality.beta=0.7]``...

    ``params`` apply over the ``device`` profile — an object whole, a mapping value by
    value (:func:`~hclt_cli.params.param_values`) — then a hybrid name's bracketed values
    over them: all of them to a hybrid, the ``runtime`` ones (threads) to a plain
    tracker; an unknown name is an error for both.

    A handle follows one target at a time: :meth:`init` again, or :meth:`reset` and then
    :meth:`init`, starts on another with the networks already loaded, since loading them
    is what takes time. Use it as a context manager, or call :meth:`close`: the hybrid's
    recovery search runs on a worker thread (a handle dropped unclosed stops it when it
    is collected). Calls from several threads are taken one at a time. The frames it
    is given are not kept beyond the call, so one buffer may be reused for every frame.
    """

    def __init__(self, name: str, *, device: str = "pc", params: Params | None = None,
                 model_dir: Path | str | None = None, calibration: Path | str | None = None) -> None:
        if not isinstance(name, str) or not name.strip():
            raise ConfigError(f"a tracker name is text such as 'kcf' or 'hclt:vittrack', got {name!r}")
        values = param_values(params)
        builder = TrackerBuilder(_path(model_dir, "model_dir"), device, tuple(values.items()),
                                 _path(calibration, "calibration"))
        self.params: HCLTParams | None = builder.hybrid_params(name) if name.startswith(HYBRID_PREFIX) else None
        """The hybrid's parameters (None for a plain tracker)."""
        checked = self.params or load_profile(device).params(values)
        runtime, self.note = runtime_for_here(checked)
        """``note`` says why the runtime differs from the profile's (no NPU here), or is None."""
        runtime.apply_opencv()
        self._tracker: Tracker = builder.build(name, runtime)
        super().__init__(name)
        self._closer.target = self._tracker

    def init(self, frame: Frame, box: BoxLike) -> TrackResult:
        """Start on ``box`` in ``frame`` (BGR ``uint8``, as OpenCV reads it), forgetting any
        earlier target; the box must lie mostly inside the frame, as for ``hclt track``.
        The answer is the box as given."""
        start = as_box(box)
        image = checked_frame(frame)
        check_init_box(start, image, self.params.runtime.input_scale if self.params is not None else 1.0)
        with self._sequence.lock:
            self.reset()
            record = self._tracker.init(image, start)
            self._sequence.begin(image)
        return TrackResult(start, 1.0, record=record if isinstance(record, FrameRecord) else None)

    def update(self, frame: Frame) -> TrackResult:
        """Track the next frame (of the size of the first)."""
        image = checked_frame(frame)
        with self._sequence.lock:
            self._sequence.check_next(image)
            if isinstance(self._tracker, HCLTracker):  # stepped, for the record itself
                return self._tracker.step(image).result()
            return self._tracker.track(image)


class HybridTracker(TrackerHandle):
    """The hybrid closed loop ``hclt:<rd>`` with the ``device`` profile's defaults under
    ``params``; ``rd=None`` takes the RD they name (LightFC for ``pc``)."""

    def __init__(self, rd: str | None = None, *, device: str = "pc", params: Params | None = None,
                 model_dir: Path | str | None = None, calibration: Path | str | None = None) -> None:
        super().__init__(hybrid_name(rd, device, params), device=device, params=params, model_dir=model_dir,
                         calibration=calibration)


def create_tracker(name: str, *, device: str = "pc", params: Params | None = None,
                   model_dir: Path | str | None = None, calibration: Path | str | None = None) -> TrackerHandle:
    """The tracker called ``name`` on the command line (see :class:`TrackerHandle`)."""
    return TrackerHandle(name, device=device, params=params, model_dir=model_dir, calibration=calibration)


def track(source: str | Path, box: BoxLike, tracker: str | None = None, *, device: str = "pc",
          params: Params | None = None, model_dir: Path | str | None = None,
          out: Path | str | None = None, video: bool = True, mcap: bool = True, live: str | None = None,
          realtime: bool = False, max_frames: int | None = None) -> Iterator[TrackResult]:
    """Track ``box`` through ``source`` as ``hclt track`` does, yielding one
    :class:`~hclt_cli.tracking.TrackResult` per frame (the first for the init frame).

    ``source`` is what ``hclt track`` takes: a video file, an image folder, a camera index,
    a stream URL. ``tracker`` is a command-line name (default: the ``device`` profile's
    hybrid); live input goes through the sampler, and for a hybrid turns on camera-motion
    compensation and the measured clock, as on the command line. With ``out`` (a folder;
    hybrids only) the run writes ``track.csv``, ``report.json`` and, unless switched off,
    ``track.mp4`` and ``track.mcap`` there, each on its own thread, byte for byte what
    ``hclt track`` writes; ``live`` (``[HOST:]PORT``) serves the run to Foxglove. Nothing
    is printed. The arguments are checked at the call; the source opens at the first
    result. Leaving a ``for`` loop over ``track(...)`` early (``break``) closes the source
    and finishes every output as the generator is let go; one kept in a variable does so
    on its ``close()`` (or use ``contextlib.closing(track(...))``).
    """
    check_names_something(str(source))
    start = as_box(box)
    values = param_values(params)
    name = tracker or hybrid_name(None, device, values)
    if not name.startswith(HYBRID_PREFIX) and (out is not None or live is not None):
        raise InputError(f"{name}: outputs and the live view need a hybrid (hclt:<rd>), whose records they write")
    plan = _plan(source, [start], name, device=device, params=values, model_dir=model_dir, out=out, video=video,
                 mcap=mcap, live=live, realtime=realtime, max_frames=max_frames, several=False)
    return _one_target(plan, start)


def _one_target(plan: RunPlan, start: Box) -> Iterator[TrackResult]:
    for _, record in Run(plan):
        if isinstance(record, TrackResult):  # a plain tracker's; its init answer is the box as given
            yield record
        else:
            assert isinstance(record, FrameRecord)
            yield _update(record, start if record.detector == "init" else None)


def track_targets(source: str | Path, boxes: Sequence[BoxLike], rd: str | None = None, *, device: str = "pc",
                  params: Params | None = None, model_dir: Path | str | None = None,
                  out: Path | str | None = None, video: bool = True, mcap: bool = True, realtime: bool = False,
                  max_frames: int | None = None) -> Iterator[list[TrackResult]]:
    """Track several targets through ``source`` as ``hclt track --init B1 --init B2 ...``
    does (one hybrid per target on one RD budget, :class:`MultiTracker`), yielding each
    frame's results in the order of ``boxes`` (the first for the init frame). ``out``
    writes what that command writes: the CSV with a ``target`` column, the video with each
    target in its colour, the MCAP log with one annotation per target. Otherwise as
    :func:`track`."""
    check_names_something(str(source))
    starts = target_boxes(boxes, "track_targets")
    if not starts:
        raise InputError("track_targets needs at least one box")
    values = param_values(params)
    name = hybrid_name(rd, device, values)
    plan = _plan(source, starts, name, device=device, params=values, model_dir=model_dir, out=out, video=video,
                 mcap=mcap, live=None, realtime=realtime, max_frames=max_frames, several=True)
    return _several_targets(plan, starts)


def _several_targets(plan: RunPlan, starts: list[Box]) -> Iterator[list[TrackResult]]:
    for _, frame in Run(plan):
        assert isinstance(frame, FrameTargets)
        first = frame.records[0].detector == "init"
        yield [_update(r, start if first else None) for r, start in zip(frame.records, starts, strict=True)]


def _update(record: FrameRecord, start: Box | None = None) -> TrackResult:
    """The answer of a hybrid's record; ``start`` for the init frame, whose answer is the
    box as given."""
    if start is not None:
        return TrackResult(start, 1.0, record=record)
    return record.result()


def _plan(source: str | Path, starts: list[Box], name: str, *, device: str, params: Mapping[str, Any] | None,
          model_dir: Path | str | None, out: Path | str | None, video: bool, mcap: bool, live: str | None,
          realtime: bool, max_frames: int | None, several: bool) -> RunPlan:
    """The run :func:`track` and :func:`track_targets` ask for, its outputs checked
    against its inputs."""
    from hclt_cli.io.address import parse_address

    if max_frames is not None:
        if isinstance(max_frames, (bool, np.bool_)) or not isinstance(max_frames, numbers.Integral):
            raise InputError(f"max_frames is a whole number of frames, got {max_frames!r}")
        if max_frames < 1:
            raise InputError(f"max_frames must be at least 1, got {max_frames}")
        max_frames = int(max_frames)
    profile = load_profile(device)
    overrides = {key: str(value) for key, value in (params or {}).items()}
    builder = TrackerBuilder(_path(model_dir, "model_dir"), device, tuple(overrides.items()))
    hybrid = name.startswith(HYBRID_PREFIX)
    run_params = builder.hybrid_params(name) if hybrid else profile.params(overrides)
    chosen = frozenset(overrides) | frozenset(parse_hybrid_name(name)[1] if hybrid else ())  # the name's brackets too
    outputs = None
    folder = _path(out, "out")
    if folder is not None and folder.exists() and not folder.is_dir():
        raise InputError(f"out {folder} is a file, not a folder")
    if folder is not None or live is not None:
        outputs = Outputs(folder, video=video and folder is not None,
                          mcap=folder / "track.mcap" if mcap and folder is not None else None,
                          live=parse_address(live) if live is not None else None, report=folder is not None)
    plan = RunPlan(str(source), run_params, builder, profile.name, starts,
                   explicit=chosen | frozenset(profile.overrides), chosen=chosen, tracker=name, several=several,
                   outputs=outputs, realtime=realtime, limit=max_frames - 1 if max_frames is not None else None,
                   limit_text=f"max_frames {max_frames}")
    plan.refuse_collisions([("the device profile", profile.path)] if profile.path else [])
    return plan


class MultiTracker(_Handle):
    """Several targets in one video: one hybrid closed loop per target, their RD's
    networks loaded once and shared, every target's RD calls paid from one RD budget
    (``switching.rd_budget`` calls per frame across all targets, or what ``f_target``
    allows for the whole frame), a LOST target's calls first.

    ``rd``, ``device``, ``params`` as for :class:`HybridTracker`. :meth:`init` takes one
    box per target; :meth:`update` answers for every target, in that order. As a
    :class:`TrackerHandle`, :meth:`init` again (or :meth:`reset`, then :meth:`init`)
    starts over on the networks already loaded. Use it as a context manager, or call
    :meth:`close`: each target's recovery search has a worker thread (a tracker dropped
    unclosed stops them when it is collected). As for :class:`TrackerHandle`, calls from
    several threads are taken one at a time, and frames are not kept beyond the call.
    """

    def __init__(self, rd: str | None = None, *, device: str = "pc", params: Params | None = None,
                 model_dir: Path | str | None = None, calibration: Path | str | None = None) -> None:
        values = param_values(params)
        name = hybrid_name(rd, device, values)
        self._builder = TrackerBuilder(_path(model_dir, "model_dir"), device, tuple(values.items()),
                                       _path(calibration, "calibration"))
        self.params: HCLTParams = self._builder.hybrid_params(name)
        """The parameters every target's hybrid runs with."""
        self._runtime, self.note = runtime_for_here(self.params)
        """``note`` says why the runtime differs from the profile's (no NPU here), or is None."""
        self._runtime.apply_opencv()
        self._rd = self._builder.rd(self.params, self._builder.group_runtime(self.params, self._runtime))
        self._loop: MultiTargetLoop | None = None
        """The targets' loops, kept for the next :meth:`init` with as many targets."""
        super().__init__(name)

    def init(self, frame: Frame, boxes: Sequence[BoxLike]) -> list[TrackResult]:
        """Start on one box per target in ``frame`` (BGR ``uint8``); a new call starts
        over, with as many targets as boxes. Each box must lie mostly inside the frame, as
        for ``hclt track``."""
        starts = target_boxes(boxes, f"{self.name}: init()")
        if not starts:
            raise InputError(f"{self.name}: init() needs at least one box")
        image = checked_frame(frame)
        check_boxes(starts, image, self.params.runtime.input_scale)
        with self._sequence.lock:
            self.reset()
            if self._loop is None or len(self._loop) != len(starts):
                self._loop = self._builder.multi(self.params, self._runtime, len(starts), rd=self._rd)
                self._closer.target = self._loop
            result = self._loop.init(image, starts)
            self._sequence.begin(image)
        return [_update(r, start) for r, start in zip(result.records, starts, strict=True)]

    def update(self, frame: Frame) -> list[TrackResult]:
        """Track every target in the next frame (of the size of the first)."""
        image = checked_frame(frame)
        with self._sequence.lock:
            self._sequence.check_next(image)
            assert self._loop is not None  # begun
            return [_update(r) for r in self._loop.step(image).records]


__all__ = ["Box", "BoxLike", "HybridTracker", "MultiTracker", "Params", "ParamsLike", "TrackResult", "TrackerHandle",
           "as_box", "create_tracker", "hybrid_name", "track", "track_targets"]
