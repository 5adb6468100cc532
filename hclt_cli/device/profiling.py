"""The real loop, timed stage by stage, for ``hclt profile``.

``hclt track`` already times each frame's capture, tracker step and sinks
(:class:`~hclt_cli.run_stats.RunStats`), and the step's six brackets
(``FrameRecord.t_camera_ms`` … ``t_update_ms``). A profile needs a finer split — the
RD's crop, network and post-processing apart, the FD apart from the observer, drawing
apart from encoding — without a second, "profiling" version of the loop whose numbers
would describe other code. So the loop runs unchanged: :class:`StageClock` wraps the
tracker's detectors, feature points and recovery in timing proxies (:class:`Timed`)
*after* ``init``, groups their calls by step, and :func:`stage_samples` splits every
frame into the stages of :data:`STAGES`:

* a detector call is timed whole, and an RD's call split by what it reports itself
  (``Detection.extras`` ``crop_s`` and ``infer_s``);
* a wrapped call made inside a bracket of the record is moved out of that bracket
  (FD re-training out of ``t_update_ms``, point re-seeding out of ``t_quality_ms``), so
  each piece of work is counted once, under its own stage.

What no stage holds — the loop's glue between the timestamps (switch decision, record
building, the calls themselves) — is left out rather than spread over the stages: the
report's ``coverage`` (stage sum over the measured frame time) shows how much that is.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from hclt_cli.detectors.base import Detection, get_spec
from hclt_cli.device.estimate import Where
from hclt_cli.device.mode import NpuCheck, npu_runtime_check
from hclt_cli.device.probe import DeviceInfo
from hclt_cli.device.report import StageSamples
from hclt_cli.errors import ConfigError, HcltError, ModelError
from hclt_cli.io.video_sink import AnnotatedVideoSink
from hclt_cli.loop.record import FrameRecord
from hclt_cli.modelstore import ModelStore
from hclt_cli.params import NARROW_SUFFIX, HCLTParams
from hclt_cli.run_stats import RunStats
from hclt_cli.runtime.backends import rknn_path
from hclt_cli.runtime.rknn import RknnSession


class Stage(NamedTuple):
    """A row of the profile: its reference kernel for estimates, and what it covers."""

    kernel: str | None
    what: str


RD_INFERENCE = "RD inference"
"""The one stage an ``rknn`` profile runs on the NPU; a calibration's ``npu_ms`` key."""

STAGES: dict[str, Stage] = {
    "capture": Stage(None, "waiting for and decoding the next frame (on live input: "
                     "the wait for the sampler)"),
    "camera motion": Stage("lk30", "background LK flow, the observer's control input "
                           "(FrameRecord.t_camera_ms)"),
    "observer": Stage(None, "Kalman predict and update or coast, and the state machine "
                      "(t_predict_ms + t_update_ms, less the calls below made inside it)"),
    "RD crop": Stage("crop255", "cutting and preparing the RD's search crop "
                     "(Detection.extras crop_s)"),
    RD_INFERENCE: Stage("backbone255", "the RD's networks (extras infer_s): on an rknn "
                        "profile, the NPU's share of an RD call"),
    "RD post-processing": Stage(None, "score map to box: decoding, penalties, smoothing "
                                "(the RD call less crop and inference)"),
    "RD unsplit": Stage(None, "RD calls of a detector that reports no crop_s/infer_s"),
    "RD update": Stage(None, "RD template updates"),
    "FD detect": Stage("dft64", "fast-detector calls, whole"),
    "FD re-training": Stage("dft64", "fast-detector model updates, whole (from RD boxes, "
                            "and its restart after a loss)"),
    "feature points": Stage("lk30", "LK follow of the target's points and the FD "
                            "correction (t_feedforward_ms), plus their retention count "
                            "and re-seeding (FeaturePoints.settle/reset)"),
    "quality": Stage(None, "histogram similarity H_k, Q_inst/Q_t and the LOST/NORMAL "
                     "hysteresis (t_quality_ms less FeaturePoints.settle)"),
    "recovery": Stage(None, "the distracted search's calls from the loop (a file runs "
                      "the search inline, so all of it; with recovery.worker = thread it "
                      "runs beside the loop and only the hand-over is here)"),
    "drawing": Stage(None, "the annotated video's overlay (draw_record)"),
}
"""Every stage a profile can report, in report order. Sinks add ``<sink> writing``."""

NOT_RUN = {
    "camera motion": "off (observer.camera_motion; hclt turns it on for live input)",
    "recovery": "never active (the target was never LOST, or recovery.use_recovery is off)",
    "RD crop": "the switch never chose the RD",
    "FD detect": "the switch never chose the FD",
}
"""Why an expected stage may have no samples (anything else: not called in this run)."""

EXPECTED = ("capture", "camera motion", "observer", "RD crop", RD_INFERENCE,
            "RD post-processing", "FD detect", "FD re-training", "feature points",
            "quality", "recovery", "drawing")
"""Stages a user looks for: listed as not run when they have no samples."""


@dataclass(frozen=True, slots=True)
class Call:
    """One timed call of a wrapped part: its method, wall time and, for a detection, the
    detector's own split of it."""

    method: str
    seconds: float
    extras: dict[str, float] = field(default_factory=dict)
    narrow: bool = False
    """A detection over the RD's narrower region (``search_scale`` below 1), which costs
    less than a usual one and is priced apart (``<rd>-narrow``)."""


class Timed:
    """Stands in for ``inner``: every attribute is ``inner``'s, and calls of ``methods``
    are timed into :meth:`take`. The loop cannot tell it from the part it wraps."""

    def __init__(self, inner: Any, methods: Iterable[str]) -> None:
        object.__setattr__(self, "_inner", inner)
        object.__setattr__(self, "_methods", frozenset(methods))
        object.__setattr__(self, "_calls", [])

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._inner, name)
        if name not in self._methods:
            return attr

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            result = attr(*args, **kwargs)
            seconds = time.perf_counter() - t0
            extras = result.extras if isinstance(result, Detection) else {}
            self._calls.append(Call(name, seconds, extras, kwargs.get("search_scale", 1.0) < 1.0))
            return result

        return timed

    def __setattr__(self, name: str, value: Any) -> None:
        setattr(self._inner, name, value)

    def take(self) -> list[Call]:
        """The calls since the last take, oldest first."""
        calls = list(self._calls)
        self._calls.clear()
        return calls


@dataclass(frozen=True, slots=True)
class StepTimes:
    """One tracker step: the record's brackets (ms) and the wrapped parts' calls."""

    record: FrameRecord
    rd: list[Call]
    fd: list[Call]
    points: list[Call]
    recovery: list[Call]


class StageClock:
    """The tracker, as a :class:`~hclt_cli.tracking.Stepper` for ``track_frames``, with its
    detectors, feature points and recovery timed and grouped by step.

    Wrap after ``tracker.init``: the init frame (template embedding, the switch's seed
    timings) is not a tracked frame and stays out of the profile. The recovery's own
    reference to the RD stays unwrapped, so a search on a worker thread never mixes
    its calls into the loop's.
    """

    def __init__(self, tracker: Any) -> None:
        self.tracker = tracker
        self.rd = tracker.rd = Timed(tracker.rd, ("detect", "update"))
        self.fd = tracker.fd = Timed(tracker.fd, ("detect", "update"))
        self.points = tracker.points = Timed(tracker.points, ("settle", "reset"))
        self.recovery: Timed | None = None
        if tracker.recovery is not None:
            self.recovery = tracker.recovery = Timed(tracker.recovery, ("start", "step", "stop"))
        self.steps: list[StepTimes] = []

    def step(self, frame: np.ndarray, frame_index: int | None = None,
             timestamp: float = math.nan) -> FrameRecord:
        record = self.tracker.step(frame, frame_index, timestamp)
        recovery = self.recovery.take() if self.recovery is not None else []
        self.steps.append(StepTimes(record, self.rd.take(), self.fd.take(), self.points.take(),
                                    recovery))
        return record


class DrawClock:
    """The annotated video sink, keeping each frame's drawing time
    (:attr:`AnnotatedVideoSink.last_draw_s`) so drawing and encoding are reported apart."""

    def __init__(self, sink: AnnotatedVideoSink) -> None:
        self.sink = sink
        self.name = sink.name
        self.path = sink.path
        self.draw_s: list[float] = []

    def write(self, frame: np.ndarray, record: FrameRecord) -> None:
        self.sink.write(frame, record)
        self.draw_s.append(self.sink.last_draw_s)

    def close(self) -> None:
        self.sink.close()


@dataclass(frozen=True)
class StageSplit:
    """The stages that ran (in report order) and why each expected one did not."""

    stages: list[StageSamples]
    not_run: dict[str, str]


def stage_samples(stats: RunStats, steps: Sequence[StepTimes], draw_s: Sequence[float], *,
                  rd_where: Where, camera_motion: bool, drawn_sink: str = "video") -> StageSplit:
    """Every frame of a run split into :data:`STAGES` and one ``<sink> writing`` stage per
    sink (``drawn_sink``'s time less its ``draw_s``).

    ``rd_where``: where the RD's networks run on the target (``npu`` for an ``rknn``
    profile, even when this host ran them on onnxruntime). ``camera_motion``: whether the
    loop estimated camera motion (otherwise its bracket timed nothing).
    """
    n = stats.frames
    samples: dict[str, list[float]] = {name: [] for name in STAGES}
    samples["capture"] = [ms / 1000.0 for ms in stats.capture_ms[:n]]
    for step in steps[:n]:
        _split_step(step, samples, camera_motion)
    for name, times in stats.sink_ms.items():
        writing = [ms / 1000.0 for ms in times[:n]]
        if name == drawn_sink:
            samples["drawing"] = list(draw_s[:n])
            writing = [t - d for t, d in zip(writing, draw_s, strict=False)]
        samples[f"{name} writing"] = writing
    stages = [
        StageSamples(name, times, rd_where if name == RD_INFERENCE else "cpu",
                     _stage(name).kernel, n, _stage(name).what)
        for name, times in samples.items() if times
    ]
    not_run = {name: NOT_RUN.get(name, "not called in this run")
               for name in EXPECTED if not samples[name]}
    return StageSplit(stages, not_run)


def _stage(name: str) -> Stage:
    return STAGES.get(name) or Stage(None, f"the {name.removesuffix(' writing')} sink's "
                                     "write calls, whole")


def _split_step(step: StepTimes, samples: dict[str, list[float]], camera_motion: bool) -> None:
    """Add one step's stages to ``samples``; each second of the step lands in one stage."""
    rec = step.record
    for call in step.rd:
        if call.method == "update":
            samples["RD update"].append(call.seconds)
        elif "infer_s" in call.extras:
            crop, infer = call.extras.get("crop_s", 0.0), call.extras["infer_s"]
            samples["RD crop"].append(crop)
            samples[RD_INFERENCE].append(infer)
            samples["RD post-processing"].append(call.seconds - crop - infer)
        else:
            samples["RD unsplit"].append(call.seconds)
    for call in step.fd:
        samples["FD detect" if call.method == "detect" else "FD re-training"].append(call.seconds)
    if step.recovery:
        samples["recovery"].append(_total(step.recovery))
    settle = _total(c for c in step.points if c.method == "settle")
    reseed = _total(c for c in step.points if c.method == "reset")
    updates = _total(c for c in (*step.rd, *step.fd) if c.method == "update")
    if camera_motion:
        samples["camera motion"].append(rec.t_camera_ms / 1000.0)
    samples["observer"].append((rec.t_predict_ms + rec.t_update_ms) / 1000.0
                               - updates - reseed - _total(step.recovery))
    samples["feature points"].append(rec.t_feedforward_ms / 1000.0 + settle + reseed)
    samples["quality"].append(rec.t_quality_ms / 1000.0 - settle)


def _total(calls: Iterable[Call]) -> float:
    return sum(call.seconds for call in calls)


def detector_costs(steps: Sequence[StepTimes], rd: str, fd: str) -> dict[str, float]:
    """Median milliseconds per call of the RD's and the FD's ``detect`` (the RD's calls
    over its narrower region apart, as ``<rd>-narrow``), and per step of everything else
    (``loop``), over a run's steps: the costs a calibration file gives the modelled
    scheduling clock (:mod:`hclt_cli.loop.clock`). Detectors that never ran are left out."""
    costs: dict[str, float] = {}
    rd_calls = [c for s in steps for c in s.rd if c.method == "detect"]
    for name, calls in ((rd, [c.seconds for c in rd_calls if not c.narrow]),
                        (rd + NARROW_SUFFIX, [c.seconds for c in rd_calls if c.narrow]),
                        (fd, [c.seconds for s in steps for c in s.fd if c.method == "detect"])):
        if calls:
            costs[name] = float(np.median(calls)) * 1000.0
    rest = [s.record.t_step_ms / 1000.0 - _total(c for c in (*s.rd, *s.fd) if c.method == "detect") for s in steps]
    if rest:
        costs["loop"] = max(float(np.median(rest)) * 1000.0, 0.0)
    return costs


def a76_cpus(device: DeviceInfo) -> tuple[int, ...]:
    """The CPUs of the Cortex-A76 cluster (empty when there is none): where a board run
    pins the loop, as the ``rk3588`` profile puts its CPU stages there."""
    return tuple(cpu for cluster in device.clusters if cluster.core == "Cortex-A76"
                 for cpu in cluster.cpus)


REFERENCE_BACKBONE = "nanotrack_v2"
"""The model whose search backbone is the ``backbone255`` reference kernel on every
machine (the rk3588 profile's RD), whatever RD the profile runs."""


def reference_backbone(store: ModelStore) -> Path | None:
    """``backbone.onnx`` of :data:`REFERENCE_BACKBONE`, or None when the store lacks it
    (the CNN kernel is then left out, and its stages take the mean ratio)."""
    try:
        return store.files(REFERENCE_BACKBONE)["backbone"]
    except ModelError:
        return None


def rd_npu_check(params: HCLTParams, store: Callable[[], ModelStore]) -> NpuCheck:
    """The board test of :func:`~hclt_cli.device.mode.npu_runtime_check` with the
    profile's own RD: its search backbone's ``.rknn`` on the profile's search core, found
    in ``store()``. Built lazily: off an RK3588 it is never called, and nothing is looked
    up."""

    def check() -> str | None:
        try:
            model = _search_rknn(params, store())
        except HcltError as err:
            return str(err)
        return npu_runtime_check(model, params.runtime.npu_core_search)()

    return check


def _search_rknn(params: HCLTParams, store: ModelStore) -> Path:
    from hclt_cli.export.convert import RKNN_MODELS  # imports onnx: only on a board

    spec = get_spec(params.runtime.rd)
    split = RKNN_MODELS.get(spec.model or "")
    if split is None:
        raise ConfigError(f"the RD {spec.name} has no NPU build (export-rknn converts "
                          f"{', '.join(RKNN_MODELS)})")
    part = next(p for p in split(store.files(spec.model or "")) if p.role == "search")
    return rknn_path(part, params.runtime.config())


def rknn_sdk_version(detector: object) -> str | None:
    """What the detector's NPU runtime says of itself (librknnrt and driver versions),
    from the first of its RKNN sessions; None for a detector on another backend."""
    sessions = [v for v in getattr(detector, "__dict__", {}).values() if isinstance(v, RknnSession)]
    return sessions[0].sdk_version() if sessions else None
