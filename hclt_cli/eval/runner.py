"""One-pass evaluation: run each tracker once over every sequence, from the first GT box.

Runs are separate from analysis (as in pytracking): this module only produces result
files (:mod:`hclt_cli.eval.results`); :mod:`hclt_cli.eval.report` scores them. Finished
(tracker, sequence) pairs are skipped, so an interrupted evaluation resumes where it
stopped. Sequences run in parallel worker processes; each worker gets an equal share of
the thread budget so that ``--jobs`` never oversubscribes the cores.
"""

from __future__ import annotations

import functools
import hashlib
import json
import multiprocessing as mp
import queue
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from hclt_cli.detectors.base import Frame
from hclt_cli.errors import DatasetError
from hclt_cli.eval.datasets import Sequence, read_frame
from hclt_cli.eval.realtime import FrameArrivals, RealtimeSetting, native_rate
from hclt_cli.eval.results import (
    FrameTiming,
    SequenceResult,
    config_path,
    read_config,
    read_result,
    write_config,
    write_result,
)
from hclt_cli.eval.step_costs import StepCosts, step_costs
from hclt_cli.loop.record import FrameRecord
from hclt_cli.loop.tracker import HCLTracker
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.trackers import TrackerBuilder
from hclt_cli.tracking import Tracker, TrackResult

PROGRESS_EVERY = 10
"""Frames between progress messages from a worker (a message per frame costs more than
a cheap tracker call)."""


@dataclass(frozen=True)
class EvalSetup:
    """Everything a worker needs to build a tracker and store what it did; picklable."""

    dataset: str
    results_dir: Path
    builder: TrackerBuilder
    runtime: RuntimeConfig
    realtime: RealtimeSetting | None = None
    """Frames arrive at a rate and a busy tracker misses them (:mod:`hclt_cli.eval.realtime`);
    None: the tracker takes every frame."""


@dataclass(frozen=True)
class Job:
    tracker: str
    sequence: Sequence


ProgressFn = Callable[[Job, int], None]
"""Called with (job, frames newly done)."""


def pending_jobs(trackers: list[str], sequences: list[Sequence], setup: EvalSetup,
                 rerun: bool = False) -> tuple[list[Job], list[Job]]:
    """Split the (tracker, sequence) pairs into (to run, already finished; with
    ``rerun``, all of them to run); the ones to run sequence by sequence, the trackers in
    the order given on each.

    A tracker's stored results count only if they were made with the configuration it
    has now (its ``config.json`` fingerprint, :func:`tracker_config`: the code, the
    libraries, the model files, and the hybrid's parameters and clock); otherwise its
    folder is stale and every sequence runs again, so a changed loop, model or profile
    never silently reuses old boxes.
    """
    todo: list[Job] = []
    done: list[Job] = []
    for name in trackers:
        config = tracker_config(name, setup)
        fresh = read_config(setup.results_dir, setup.dataset, name) == config
        for seq in sequences:
            job = Job(name, seq)
            stored = read_result(setup.results_dir, setup.dataset, name, seq.name) if fresh else None
            complete = (stored is not None and len(stored.boxes) == len(seq.frames)
                        and (stored.timeline is not None) == (setup.realtime is not None))
            (done if complete and not rerun else todo).append(job)
    # Sequence by sequence, every tracker on it in turn: a tracker's FPS is then measured
    # beside the others' on the same sequence, so that a change of the machine's load
    # during a long run moves every tracker's figure alike and their ratios hold.
    order = {s.name: i for i, s in enumerate(sequences)}
    todo.sort(key=lambda j: order[j.sequence.name])
    return todo, done


def replaced_configs(trackers: list[str], setup: EvalSetup) -> dict[str, list[str]]:
    """The trackers whose stored results were made with another configuration than the one
    they have now, and so are run again over them (:func:`pending_jobs`), each with what
    differs: a changed parameter by its dotted name, else the part of the fingerprint
    (``source``, ``models``, ``libraries``…). For the caller to say so before it happens:
    the earlier results are gone once the runs end."""
    changed: dict[str, list[str]] = {}
    for name in trackers:
        stored = read_config(setup.results_dir, setup.dataset, name)
        if stored is None or not any(config_path(setup.results_dir, setup.dataset, name).parent.glob("*.txt")):
            continue
        config = tracker_config(name, setup)
        if stored == config:
            continue
        differs = [key for key in sorted(set(stored) | set(config)) if stored.get(key) != config.get(key)]
        if differs == ["params"]:
            differs = _differing(stored["params"], config["params"]) or differs
        changed[name] = differs
    return changed


def _differing(a: Any, b: Any, prefix: str = "") -> list[str]:
    """The dotted names at which two nested dicts differ."""
    if not (isinstance(a, dict) and isinstance(b, dict)):
        return [prefix] if a != b and prefix else []
    return [name for key in sorted(set(a) | set(b))
            for name in _differing(a.get(key), b.get(key), f"{prefix}.{key}" if prefix else str(key))]


def tracker_config(name: str, setup: EvalSetup) -> dict[str, Any]:
    """What determines a tracker's output, as stored beside its results: its name, the
    package's source (:func:`source_fingerprint`), the library versions, the processor
    (:func:`cpu_identity`), the sha256 of the model files it loads, for a hybrid its
    full parameters and scheduling clock, in a real-time evaluation the setting and every
    modelled cost its steps are charged, and on an NPU backend the builds it runs."""
    from hclt_cli.trackers import HYBRID_PREFIX

    config: dict[str, Any] = {"tracker": name, "source": source_fingerprint(), "libraries": library_versions(),
                              "cpu": cpu_identity()}
    if name.startswith(HYBRID_PREFIX):
        params = setup.builder.hybrid_params(name)
        config["params"] = params.as_dict()
        config["clock"] = setup.builder.clock(params).describe()
    if setup.realtime is not None:
        config["realtime"] = {**setup.realtime.describe(), "costs": step_costs(name, setup.builder).describe()}
    detectors = setup.builder.detectors_of(name)
    config["models"] = _model_digests(detectors, setup.builder)
    if setup.runtime.backend != "onnxruntime":
        config["runtime"] = {"backend": setup.runtime.backend, "rknn_int8_search": setup.runtime.rknn_int8_search,
                             "builds": _build_digests(detectors, setup.builder)}
    return json.loads(json.dumps(config))


@functools.cache
def source_fingerprint() -> str:
    """The fingerprint of this installation's package (:func:`package_fingerprint`)."""
    from hclt_cli.modelstore.manifest import find_manifest

    return package_fingerprint(Path(__file__).resolve().parents[1], find_manifest())


def package_fingerprint(package: Path, manifest: Path) -> str:
    """sha256 over every source file of ``package`` (its ``.py`` files and profiles, by
    relative path and content) and the model ``manifest``: any change to the code may
    change the boxes, so it invalidates stored results."""
    digest = hashlib.sha256()
    for path in sorted(p for pattern in ("*.py", "*.toml") for p in package.rglob(pattern)):
        digest.update(str(path.relative_to(package)).encode() + b"\0" + path.read_bytes())
    digest.update(b"manifest\0" + manifest.read_bytes())
    return digest.hexdigest()


def library_versions() -> dict[str, str]:
    """The numerical libraries whose versions can change a result."""
    import cv2
    import onnxruntime

    return {"numpy": np.__version__, "opencv": cv2.__version__, "onnxruntime": onnxruntime.__version__}


@functools.cache
def cpu_identity() -> dict[str, str]:
    """The processor, as far as it can change a result: onnxruntime and OpenCV choose
    their kernels by the instruction sets the CPU reports, kernels round differently, and
    a hybrid's track can diverge from a last-bit difference. So results made on another
    CPU (a copied results folder) are made again here. ``isa`` is a digest of the CPU's
    feature flags as ``/proc/cpuinfo`` lists them (of none where there is no such file)."""
    import platform

    from hclt_cli.device.probe import parse_cpuinfo

    cpuinfo = Path("/proc/cpuinfo")
    text = cpuinfo.read_text(errors="replace") if cpuinfo.is_file() else ""
    model, _ = parse_cpuinfo(text)
    flags = next((line.split(":", 1)[1].split() for line in text.splitlines()
                  if line.split(":", 1)[0].strip() in ("flags", "Features")), [])
    return {"machine": platform.machine(), "model": model or platform.processor() or "unknown",
            "isa": hashlib.sha256(" ".join(sorted(flags)).encode()).hexdigest()[:16]}


def _build_digests(detectors: list[str], builder: TrackerBuilder) -> dict[str, str]:
    """sha256 of the NPU build records (recipes, calibration crops) in the detectors'
    ``rknn/`` folders: an RD alone on an NPU backend runs those builds, not its ONNX
    alone, so a new conversion makes its results again."""
    from hclt_cli.detectors.base import detector_specs

    specs = detector_specs()
    digests = {}
    for name in detectors:
        spec = specs.get(name)
        if spec is not None and spec.model:
            folder = builder.store().folder(spec.model) / "rknn"
            for path in sorted(folder.glob("*.json")) + sorted(folder.glob("*.npz")):
                digests[f"{name}/{path.name}"] = hashlib.sha256(path.read_bytes()).hexdigest()
    return digests


def _model_digests(detectors: list[str], builder: TrackerBuilder) -> dict[str, list[str]]:
    """sha256 of each model file the detectors load, from the manifest (the store refuses
    any file that does not match it)."""
    from hclt_cli.detectors.base import detector_specs

    specs = detector_specs()
    digests = {}
    for name in detectors:
        spec = specs.get(name)
        if spec is not None and spec.model:
            entry = builder.store().manifest.get(spec.model)
            digests[name] = [f.sha256 for f in entry.files]
    return digests


def mark_configs(trackers: list[str], setup: EvalSetup) -> None:
    """Record each tracker's configuration before its runs start (see :func:`pending_jobs`)."""
    for name in trackers:
        write_config(setup.results_dir, setup.dataset, name, tracker_config(name, setup))


def run_job(job: Job, setup: EvalSetup, progress: Callable[[int], None]) -> SequenceResult:
    """Track one sequence with one tracker and write its result files."""
    out, records = track_job(job, setup, progress)
    write_result(setup.results_dir, setup.dataset, job.tracker, job.sequence.name, out, records)
    return out


def track_job(job: Job, setup: EvalSetup, progress: Callable[[int], None]) -> tuple[SequenceResult, list[FrameRecord]]:
    """Track one sequence with one tracker: its result and, for a hybrid, its records
    (written by the caller, so that a run that dies part-way leaves no file).

    In a real-time evaluation the tracker takes only the frames that arrive while it is
    free (:class:`~hclt_cli.eval.realtime.FrameArrivals`, on the modelled step costs of
    :mod:`hclt_cli.eval.step_costs`); the others are answered with its last box and its
    last confidence, and are never decoded. The hybrid is told each frame's own index,
    so that it knows how many frames passed since the last one it took."""
    setup.runtime.apply_opencv()
    tracker = setup.builder.build(job.tracker, setup.runtime)
    try:
        return _track_sequence(tracker, job, setup, progress)
    finally:  # a sequence that stops the job (a corrupt frame) still stops the tracker's worker
        close = getattr(tracker, "close", None)
        if close is not None:
            close()


def _track_sequence(tracker: Tracker, job: Job, setup: EvalSetup,
                    progress: Callable[[int], None]) -> tuple[SequenceResult, list[FrameRecord]]:
    """:func:`track_job`'s frames, through ``tracker``."""
    seq = job.sequence
    n = len(seq.frames)
    arrivals, costs = _realtime_rule(job, setup)
    timeline: list[FrameTiming] = []
    boxes, scores = [seq.init_box], np.ones(n)
    tracker_s, frame_s = np.zeros(n), np.zeros(n)
    t_frame = time.perf_counter()
    frame = read_frame(seq.frames[0])
    _check_first_box(seq, frame)
    shape = frame.shape
    t_call = time.perf_counter()
    first = tracker.init(frame, seq.init_box)
    tracker_s[0] = time.perf_counter() - t_call
    frame_s[0] = time.perf_counter() - t_frame
    if arrivals is not None and costs is not None:
        timeline.append(_timing(arrivals, 0, 0, costs.init_seconds(frame.shape)))
    records = [first] if isinstance(first, FrameRecord) else []
    for k in range(1, n):
        if arrivals is not None and costs is not None and not arrivals.takes(k):
            boxes.append(boxes[-1])
            scores[k] = scores[k - 1]
            last = timeline[-1]
            timeline.append(FrameTiming(k, arrivals.arrival_s(k) * 1000.0, last.answer_of, 0.0, last.busy_until_ms))
        else:
            t_frame = time.perf_counter()
            frame = read_frame(seq.frames[k])
            if frame.shape != shape:
                raise DatasetError(f"{seq.name}: frame {seq.frames[k]} is {frame.shape[1]}x{frame.shape[0]} but the "
                                   f"first is {shape[1]}x{shape[0]}; all frames of a sequence must have one size")
            result = _track_frame(tracker, frame, k)
            frame_s[k] = time.perf_counter() - t_frame
            tracker_s[k] = result.time_s
            boxes.append(result.box)
            scores[k] = result.score
            if result.record is not None:
                records.append(result.record)
            if arrivals is not None and costs is not None:
                timeline.append(_timing(arrivals, k, k, costs.step_seconds(result, frame.shape)))
        if k % PROGRESS_EVERY == 0:
            progress(PROGRESS_EVERY)
    progress(n - PROGRESS_EVERY * ((n - 1) // PROGRESS_EVERY))
    return SequenceResult(tuple(boxes), scores, tracker_s, frame_s,
                          timeline=tuple(timeline) if arrivals is not None else None), records


def _realtime_rule(job: Job, setup: EvalSetup) -> tuple[FrameArrivals | None, StepCosts | None]:
    """The arrival rule and the step costs of a real-time evaluation; (None, None) otherwise."""
    if setup.realtime is None:
        return None, None
    fps = setup.realtime.fps or native_rate(job.sequence.path, setup.dataset)[0]
    return FrameArrivals(fps, setup.realtime.grace), step_costs(job.tracker, setup.builder)


def _timing(arrivals: FrameArrivals, index: int, answer_of: int, cost_s: float) -> FrameTiming:
    """The tracker takes frame ``index`` at a step cost of ``cost_s``."""
    busy_until = arrivals.took(index, cost_s)
    return FrameTiming(index, arrivals.arrival_s(index) * 1000.0, answer_of, cost_s * 1000.0, busy_until * 1000.0)


def _check_first_box(seq: Sequence, frame: np.ndarray) -> None:
    """A :class:`DatasetError` if the ground truth's first box has no area or lies wholly
    outside the first frame: no tracker can start there, and its scores would be noise.
    A box partly outside is a benchmark's own case (a target entering the view) and stays."""
    box, (h, w) = seq.init_box, frame.shape[:2]
    text = ",".join(f"{v:g}" for v in box.as_tuple())
    if not box.is_finite() or box.w <= 0 or box.h <= 0:
        raise DatasetError(f"{seq.name}: the ground truth's first box {text} has no area")
    if box.clipped(w, h).area <= 0:
        raise DatasetError(f"{seq.name}: the ground truth's first box {text} lies outside the {w}x{h} frame")


def _track_frame(tracker: Tracker, frame: Frame, index: int) -> TrackResult:
    """``tracker.track(frame)``; the hybrid is stepped with the frame's index, so that
    frames it did not take count as time passed (``Δt`` > 1)."""
    if not isinstance(tracker, HCLTracker):
        return tracker.track(frame)
    return tracker.step(frame, frame_index=index).result()


def _worker(job: Job, setup: EvalSetup, messages: Any) -> None:
    run_job(job, setup, lambda n: messages.put((job.tracker, job.sequence.name, n)))


def run_jobs(jobs: list[Job], setup: EvalSetup, workers: int, progress: ProgressFn) -> None:
    """Run ``jobs``; with ``workers`` > 1 in a process pool, each worker on
    ``intra_op_threads // workers`` threads (at least 1). Errors in a worker re-raise here."""
    if workers <= 1 or len(jobs) <= 1:
        for job in jobs:
            run_job(job, setup, functools.partial(progress, job))
        return
    share = max(1, setup.runtime.intra_op_threads // workers)
    worker_setup = replace(setup, runtime=replace(setup.runtime, intra_op_threads=share, opencv_threads=1))
    by_key = {(j.tracker, j.sequence.name): j for j in jobs}
    ctx = mp.get_context("spawn")
    with ctx.Manager() as manager, ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        messages = manager.Queue()
        futures: set[Future] = {pool.submit(_worker, job, worker_setup, messages) for job in jobs}
        try:
            while futures:
                finished, futures = wait(futures, timeout=0.2, return_when=FIRST_COMPLETED)
                for key, n in _drain(messages):
                    progress(by_key[key], n)
                for fut in finished:
                    fut.result()
            for key, n in _drain(messages):
                progress(by_key[key], n)
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise


def _drain(messages: Any) -> Iterator[tuple[tuple[str, str], int]]:
    while True:
        try:
            tracker, seq, n = messages.get_nowait()
        except queue.Empty:
            return
        yield (tracker, seq), n
