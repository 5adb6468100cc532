"""Whole trackers, as ``hclt eval`` and ``hclt track`` see them: ``init`` once, then
``track`` every frame.

Names on the command line: every registered detector (``kcf``, ``nanotrack-v3``...) runs
on its own through :class:`DetectorTracker`; ``cv2-*`` are OpenCV's own trackers as
baselines (:mod:`hclt_cli.baselines`); ``hclt:<rd>`` is the hybrid closed loop.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, cast

from hclt_cli.detectors.base import Detector, FastDetector, Frame, ReliableDetector, detector_specs, get_spec
from hclt_cli.errors import ConfigError
from hclt_cli.geometry import Box
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.tracking import Tracker, TrackResult, registered_trackers


class DetectorTracker:
    """A detector run on its own, the way its upstream tracker runs it: search around
    the last box at the last box's size, take the detection, and let the detector adapt
    its model (KCF re-trains; the Siamese templates stay as taken on frame 1)."""

    def __init__(self, detector: Detector) -> None:
        self.detector = detector
        self.name = detector.name
        self._box: Box | None = None

    def init(self, frame: Frame, box: Box) -> None:
        self.detector.init(frame, box)
        self._box = box

    def track(self, frame: Frame) -> TrackResult:
        assert self._box is not None, "init() first"
        t0 = time.perf_counter()
        det = self.detector.detect(frame, self._box.center, self._box.size)
        self.detector.update(frame, det.box)
        elapsed = time.perf_counter() - t0
        self._box = det.box
        return TrackResult(det.box, det.score, elapsed, {"penalized_score": det.penalized_score})


def tracker_names() -> dict[str, str]:
    """Every name ``hclt eval --trackers`` accepts, with a one-line summary."""
    import hclt_cli.baselines  # noqa: F401  (registers cv2-*)

    names = {name: spec.summary for name, spec in detector_specs().items()}
    names.update({name: summary for name, (_, summary) in registered_trackers().items()})
    return dict(sorted(names.items()))


HYBRID_PREFIX = "hclt:"


def split_tracker_list(text: str) -> list[str]:
    """Split ``--trackers`` on commas outside brackets, so that
    ``kcf,hclt:nanotrack-v3[rd_share=0.33,beta=0.7]`` is two names; each name once."""
    names, depth, current = [], 0, ""
    for ch in text:
        depth += ch == "["
        depth -= ch == "]"
        if ch == "," and depth == 0:
            names.append(current.strip())
            current = ""
        else:
            current += ch
    names.append(current.strip())
    return list(dict.fromkeys(n for n in names if n))  # a name given twice is run and counted once


def parse_hybrid_name(name: str) -> tuple[str, dict[str, str]]:
    """``hclt:<rd>[name=value,...]`` → (rd, parameter overrides).

    The bracketed overrides are part of the name, so each variant gets its own results
    folder and several variants can be compared in one run.
    """
    from hclt_cli.params import parse_assignments

    body = name[len(HYBRID_PREFIX):]
    overrides: dict[str, str] = {}
    if "[" in body:
        if not body.endswith("]"):
            raise ConfigError(f"bad tracker name {name!r}: expected hclt:<rd>[name=value,...]")
        body, inner = body[:-1].split("[", 1)
        parts = [a for a in inner.split(",") if a.strip()]
        overrides = parse_assignments(parts)
        keys = [a.split("=", 1)[0].strip() for a in parts]
        twice = sorted({k for k in keys if keys.count(k) > 1})
        if twice:
            raise ConfigError(f"bad tracker name {name!r}: {', '.join(twice)} given twice")
        if {"rd", "runtime.rd"} & set(keys):
            raise ConfigError(f"bad tracker name {name!r}: the RD is the name's (hclt:<rd>), not a bracketed value")
    if not body.strip():
        raise ConfigError(f"bad tracker name {name!r}: the hybrid needs its RD, hclt:<rd> (e.g. hclt:vittrack)")
    return body.strip(), overrides


@dataclass(frozen=True)
class TrackerBuilder:
    """Builds trackers by name; picklable, so evaluation workers can build their own.

    ``model_dir`` overrides where models are looked for (``--model-dir``); None means
    ``HCLT_MODEL_DIR`` or the user cache (:class:`hclt_cli.modelstore.ModelStore`).
    ``profile`` and ``overrides`` configure ``hclt:<rd>`` trackers (device profile, then
    ``(name, value)`` overrides — ``--param`` text, or the library's typed values — then
    the name's own bracketed values). ``calibration`` is a
    board's calibration file whose detector costs replace the profile's in the modelled
    scheduling clock.
    """

    model_dir: Path | None = None
    profile: str = "pc"
    overrides: tuple[tuple[str, Any], ...] = ()
    calibration: Path | None = None

    def store(self) -> Any:
        from hclt_cli.modelstore import ModelStore

        return ModelStore.from_env(self.model_dir)

    def detector(self, name: str, runtime: RuntimeConfig, kind: str | None = None) -> Detector:
        """Resolve a detector's model files through the store and build it."""
        spec = get_spec(name)
        if kind is not None and spec.kind != kind:
            raise ConfigError(f"{name!r} is not {'a reliable (RD)' if kind == 'rd' else 'a fast (FD)'} detector")
        files = self.store().files(spec.model) if spec.model else None
        return spec.build(files, runtime)

    def hybrid_params(self, name: str) -> Any:
        """The parameters an ``hclt:`` tracker of this name runs with."""
        from hclt_cli.params import load_profile

        rd, from_name = parse_hybrid_name(name)
        return load_profile(self.profile).params({**dict(self.overrides), **from_name, "runtime.rd": rd})

    def clock(self, params: Any) -> Any:
        """The scheduling clock ``params`` ask for: the wall clock for ``measured``, else
        the modelled one with the profile's costs (and the calibration's over them)."""
        from hclt_cli.loop.clock import MeasuredClock, modelled_clock

        if params.switching.clock == "measured":
            return MeasuredClock()
        return modelled_clock(self.cost_tables(), params.runtime.rd, params.runtime.fd)

    def cost_tables(self) -> list[tuple[str, dict[str, float]]]:
        """The cost tables the modelled costs come from, each with its source: the
        profile's ``[costs]``, then the calibration's detector costs over them."""
        from hclt_cli.params import load_profile

        tables: list[tuple[str, dict[str, float]]] = [(f"profile {self.profile}", load_profile(self.profile).costs)]
        if self.calibration is not None:
            from hclt_cli.device.calibration import load_calibration

            tables.append((f"calibration {self.calibration}", load_calibration(self.calibration).detector_ms))
        return tables

    def hybrid(self, params: Any, runtime: RuntimeConfig, name: str | None = None, clock: Any = None, *,
               rd: ReliableDetector | None = None, budget: Any = None) -> Any:
        """The closed loop over the RD and FD that ``params`` name, with the distracted
        search when it is on, on ``clock`` (default: :meth:`clock`). ``rd`` is an RD
        already built (another target's twin, :mod:`hclt_cli.detectors.sharing`);
        ``budget`` an RD budget the loop is given instead of owning one."""
        from hclt_cli.loop.recovery import DistractedSearch
        from hclt_cli.loop.sweep import GlobalSweep
        from hclt_cli.loop.tracker import HCLTracker

        # The registry's kind check makes these the protocols the loop needs.
        rd = rd or self.rd(params, runtime)
        fd = cast(FastDetector, self.detector(params.runtime.fd, runtime, kind="fd"))
        theta_p = params.quality.theta_p
        recovery = None
        if params.recovery.use_recovery:
            sweep = GlobalSweep(rd, params.sweep, theta_p) if params.sweep.use_sweep else None
            recovery = DistractedSearch(rd, params.recovery, theta_p, sweep)
        return HCLTracker(rd, fd, params, recovery=recovery, name=name or f"{HYBRID_PREFIX}{params.runtime.rd}",
                          clock=clock or self.clock(params), budget=budget)

    def rd(self, params: Any, runtime: RuntimeConfig) -> ReliableDetector:
        """The RD ``params`` name, its networks loaded."""
        return cast(ReliableDetector, self.detector(params.runtime.rd, runtime, kind="rd"))

    def multi(self, params: Any, runtime: RuntimeConfig, targets: int, rd: ReliableDetector | None = None) -> Any:
        """A closed loop over ``targets`` targets (:mod:`hclt_cli.loop.multi`): one hybrid
        per target, their RDs twins of ``rd`` (built here when not given: one set of
        sessions for all), their RD calls paid from one shared budget."""
        from hclt_cli.detectors.sharing import twin
        from hclt_cli.loop.budget import RDBudget
        from hclt_cli.loop.multi import MultiTargetLoop, TargetBudget

        if targets < 1:
            raise ConfigError("a multi-target run needs at least one target")
        shared = RDBudget(None, params.switching.rd_budget_window)
        first = rd or self.rd(params, self.group_runtime(params, runtime))
        rds = [first, *(twin(first) for _ in range(targets - 1))]
        trackers = [self.hybrid(params, runtime, rd=one, budget=TargetBudget(shared, len(rds))) for one in rds]
        return MultiTargetLoop(trackers, shared, self.group_threads(params, runtime))

    def group_threads(self, params: Any, runtime: RuntimeConfig) -> int:
        """Threads that step a multi-target group's targets at once: ``runtime.target_threads``,
        or (0) one per ``intra_op_threads`` cores of the machine."""
        return int(params.runtime.target_threads or max(1, (os.cpu_count() or 1) // runtime.intra_op_threads))

    def group_runtime(self, params: Any, runtime: RuntimeConfig) -> RuntimeConfig:
        """The runtime a multi-target group's RD runs on, given the one a lone target's
        would: where the targets step at once on several threads, each RD call may use
        the cores of all of them, its pools never spinning (``shared_cores``). Most
        frames carry one target's RD call, not two: that call then runs on every core
        instead of one, while the other targets' steps, the FD's and the loop's, take a
        moment of one; two calls at once share the cores as two one-thread calls would.
        The boxes are those of one-thread calls: onnxruntime's CPU kernels split an
        operator's outputs among their threads, each output summed as one thread sums it
        (``tests/test_multi.py`` holds a group stepped at once on these sessions to the
        records of one stepped in turn on one-thread sessions)."""
        threads = self.group_threads(params, runtime)
        if threads == 1 or runtime.backend != "onnxruntime":  # an NPU's calls take no CPU threads
            return runtime
        return replace(runtime, intra_op_threads=runtime.intra_op_threads * threads, shared_cores=True)

    def sparse(self, name: str, runtime: RuntimeConfig) -> Tracker:
        """A ``skip:`` or ``interleave:`` baseline (:mod:`hclt_cli.sparse`), its FD the
        profile's."""
        from hclt_cli.params import load_profile
        from hclt_cli.sparse import SparseRD, parse_sparse_name

        parsed = parse_sparse_name(name)
        rd = cast(ReliableDetector, self.detector(parsed.rd, runtime, kind="rd"))
        fd = None
        if parsed.kind == "interleave":
            fd = cast(FastDetector, self.detector(load_profile(self.profile).params().runtime.fd, runtime, kind="fd"))
        return SparseRD(name, rd, parsed.share, fd)

    def detectors_of(self, name: str) -> list[str]:
        """The detectors a tracker of this name runs (their models fix its output)."""
        from hclt_cli.params import load_profile
        from hclt_cli.sparse import is_sparse, parse_sparse_name

        if name.startswith(HYBRID_PREFIX):
            params = self.hybrid_params(name)
            return [params.runtime.rd, params.runtime.fd]
        if is_sparse(name):
            parsed = parse_sparse_name(name)
            fd = load_profile(self.profile).params().runtime.fd
            return [parsed.rd] + ([fd] if parsed.kind == "interleave" else [])
        return [name]

    def check(self, names: list[str], runtime: RuntimeConfig) -> None:
        """Fail before any run starts on an unknown name or a missing/corrupt model: each
        tracker is built once and closed."""
        from hclt_cli.sparse import is_sparse, parse_sparse_name

        known = tracker_names()
        for name in names:
            if name.startswith(HYBRID_PREFIX):
                parse_hybrid_name(name)
                self.hybrid_params(name)
            elif is_sparse(name):
                parse_sparse_name(name)
            elif name not in known:
                raise ConfigError(f"unknown tracker {name!r}; known: {', '.join(known)}, or hclt:<rd>")
            close = getattr(self.build(name, runtime), "close", None)
            if close is not None:
                close()

    def build(self, name: str, runtime: RuntimeConfig) -> Tracker:
        import hclt_cli.baselines  # noqa: F401
        from hclt_cli.sparse import is_sparse

        if name.startswith(HYBRID_PREFIX):
            return self.hybrid(self.hybrid_params(name), runtime, name)
        if is_sparse(name):
            return self.sparse(name, runtime)
        if name in registered_trackers():
            return registered_trackers()[name][0](self.store(), runtime)
        if name in detector_specs():
            return DetectorTracker(self.detector(name, runtime))
        raise ConfigError(f"unknown tracker {name!r}; known: {', '.join(tracker_names())}, or hclt:<rd>")
