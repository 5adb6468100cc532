"""The HCLT per-frame closed loop (paper Algorithm 1, with its formulas repaired).

For each frame: predict with the observer (feedback) → choose RD or FD (switching) →
detect around the predicted centre → follow the feature points (feedforward) and, on FD
frames, correct the box by their flow and apply the drift guard → score the quality and
step the LOST/NORMAL state machine → update the observer (or coast, while LOST) and
re-train the FD from RD boxes → emit a :class:`FrameRecord`.

This module is the loop's decisions, in the order it takes them. Its bookkeeping is done
by parts beside it, one job each: the working resolution (:mod:`~hclt_cli.loop.input_scale`),
the stage times (:mod:`~hclt_cli.loop.stage_times`), the detectors' warm-up
(:mod:`~hclt_cli.loop.warmup`), the detection stage and its answers to the FD's doubts
(:mod:`~hclt_cli.loop.detection`), the FD's training (:mod:`~hclt_cli.loop.fd_training`),
the feature points' cadence (:mod:`~hclt_cli.loop.point_cadence`), the jump proof
(:mod:`~hclt_cli.loop.jump_proof`), the loss and its searches
(:mod:`~hclt_cli.loop.reacquisition`) and the record, assembled once per frame from the
stages' results (:mod:`~hclt_cli.loop.assembly`).

The loop knows nothing of files, terminals or threads: frames come in, records go out.
Recovery (the distracted search) plugs in through :class:`Recovery`; with none, a LOST
target is re-acquired only when the detector finds it again around the coasting
prediction.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from hclt_cli.detectors.base import FastDetector, Frame, ReliableDetector
from hclt_cli.geometry import Box
from hclt_cli.loop.assembly import (
    Calls,
    Correction,
    Detected,
    Prediction,
    Scored,
    Settled,
    Swept,
    assemble,
    init_record,
    so_far,
)
from hclt_cli.loop.budget import RDBudget
from hclt_cli.loop.camera_motion import CameraMotion
from hclt_cli.loop.clock import Clock, MeasuredClock
from hclt_cli.loop.detection import DetectionStage, strays
from hclt_cli.loop.fd_training import FDTraining
from hclt_cli.loop.feedforward import FeaturePoints, PointFlow
from hclt_cli.loop.input_scale import InputScale
from hclt_cli.loop.jump_proof import JumpProof
from hclt_cli.loop.loss import Recovery
from hclt_cli.loop.observer import ObserverState, TrackingStateObserver
from hclt_cli.loop.point_cadence import PointCadence
from hclt_cli.loop.quality import AppearanceReference, HistogramSimilarity, Hysteresis, QualityScore, TrackState
from hclt_cli.loop.reacquisition import Reacquisition
from hclt_cli.loop.record import FrameRecord
from hclt_cli.loop.rivals import RivalCheck
from hclt_cli.loop.stage_times import StageTimer
from hclt_cli.loop.sweep import GlobalSweep
from hclt_cli.loop.switching import Choice, Switch
from hclt_cli.loop.warmup import warm_up
from hclt_cli.params import HCLTParams
from hclt_cli.tracking import TrackResult


class HCLTracker:
    """Hybrid Closed-Loop Tracker over one RD and one FD.

    Also a :class:`hclt_cli.tracking.Tracker` (``init`` / ``track``), so ``hclt eval``
    scores it beside the plain detectors; ``track`` returns ``Q_t`` as the confidence,
    0 while LOST. ``rd``, ``fd``, ``points`` and ``recovery`` are looked up on every call,
    so that a profiler may wrap them after ``init``.
    """

    def __init__(self, rd: ReliableDetector, fd: FastDetector, params: HCLTParams, recovery: Recovery | None = None,
                 name: str | None = None, clock: Clock | None = None, budget: RDBudget | None = None) -> None:
        self.rd, self.fd, self.params, self.recovery = rd, fd, params, recovery
        self.clock = clock or MeasuredClock()
        """What the switch is told each step cost (:mod:`hclt_cli.loop.clock`)."""
        self.name = name or f"hclt:{rd.name}"
        self.observer = TrackingStateObserver(params.observer)
        self.budget = budget or RDBudget(None, params.switching.rd_budget_window)
        """Every RD call of a step is granted by it and counted (:mod:`hclt_cli.loop.budget`);
        given, it is a target's account at a budget several targets share
        (:mod:`hclt_cli.loop.multi`), whose owner advances it."""
        self.switch = Switch(params.switching, self.budget)
        self.quality = QualityScore(params.quality)
        self.hysteresis = Hysteresis(params.hysteresis)
        self.histogram = HistogramSimilarity(params.quality)
        self.appearance = AppearanceReference(params.quality.handover_similarity)
        self.points = FeaturePoints(params.feedforward, params.quality)
        self.camera = CameraMotion(params.observer.camera_max_points)
        sweep = (GlobalSweep(rd, params.sweep, params.quality.theta_p)
                 if params.sweep.use_sweep and recovery is None else None)
        self.rivals = RivalCheck(self.histogram)
        """The other targets of a multi-target loop, which sets them before each step."""
        self.reacquire = Reacquisition(sweep, self.appearance, self.histogram, self.rivals)
        self.input, self.cadence = InputScale(params.runtime.input_scale), PointCadence()
        self.fd_training, self.jumps = FDTraining(), JumpProof(self.appearance, self.histogram)
        self.detection = DetectionStage(self.switch, self.budget, self.fd_training)
        self.box: Box | None = None
        """Last reported box, in working coordinates."""
        self.frame_index = 0
        self._rd_vouch = 1.0
        """``clip(c_det/θ_p)`` of the last RD detection the track took (the record's ``rd_vouch``)."""

    # -- Tracker protocol ---------------------------------------------------------------

    def init(self, frame: Frame, box: Box, frame_index: int = 0, timestamp: float = math.nan) -> FrameRecord:
        work, box = self.input.frame(frame), self.input.box(box)
        self.rd.init(work, box)
        self.fd.init(work, box)
        self.observer.reset(box)
        self.histogram.set_template(work, box)
        self.appearance.reset()
        self.cadence.reset(self.points, work, box, frame_index)
        self.camera.reset()
        if self.params.observer.camera_motion:
            self.camera.estimate(work, box)
        self.quality.reset()
        self.hysteresis.reset()
        self.switch.reset()
        self.budget.reset()
        self.reacquire.reset(frame_index, box)
        warm_up(self.rd, self.fd, work, box, self.clock, self.switch)
        self.fd_training.reset()
        self.detection.reset(frame_index)
        self.jumps.reset()
        self.box, self.frame_index, self._rd_vouch = box, frame_index, 1.0
        return self.input.record(init_record(frame_index, timestamp, box, self.quality.q_t, self.observer.posterior))

    def close(self) -> None:
        """Stop the recovery worker, if any (idempotent)."""
        if self.recovery is not None:
            self.recovery.close()

    def track(self, frame: Frame) -> TrackResult[FrameRecord]:
        """The :class:`~hclt_cli.tracking.Tracker` protocol's step: :meth:`step`'s record as
        an answer."""
        return self.step(frame).result()

    # -- the loop ------------------------------------------------------------------------

    def step(self, frame: Frame, frame_index: int | None = None, timestamp: float = math.nan) -> FrameRecord:
        """Track one frame; ``frame_index`` (default: previous + 1) gives the time step
        ``Δt`` in frames, which exceeds 1 when a live sampler dropped frames.

        The stages run in the paper's order, each timed into the record: camera motion,
        the observer's prediction, the switch and the chosen detector, the feature-point
        correction, the quality score and hysteresis, the state update, the sweep."""
        last = self.box
        assert last is not None, "init() first"
        timer = StageTimer()
        index = self.frame_index + 1 if frame_index is None else frame_index
        dt = float(max(index - self.frame_index, 1))
        self.frame_index = index
        work = self.input.frame(frame)
        lost = self.hysteresis.state is TrackState.LOST
        with timer.stage("camera"):
            v_cam = self.camera.estimate(work, last, dt) if self.params.observer.camera_motion else None
        with timer.stage("predict"):
            prediction = self._predict(work, last, dt, v_cam, lost)
        self.budget.share_searches(lost and self.reacquire.search_shrunk(last))
        decision = self.switch.choose(self.quality.q_t, lost)
        with timer.stage("detect"):
            detected = self.detection.detect(self.rd, self.fd, work, index, decision, prediction, last, lost,
                                             self.params)
        with timer.stage("feedforward"):
            flow = self.cadence.follow(self.points, work, index, prediction.center, self.params.feedforward)
            correction = _correct(detected, prediction.anchor, flow, self.params)
        with timer.stage("quality"):
            scored = self._score(work, correction, detected, flow,
                                 lost and (detected.choice is not Choice.RD or self.rivals.occupied(correction.box)))
        with timer.stage("update"):
            settle = self._settle_lost if scored.state is TrackState.LOST else self._settle
            settled = settle(work, last, correction, detected, lost, scored)
        with timer.stage("sweep"):
            swept = self._sweep_step(work, settled, correction.c_det)
        self.box = swept.box
        if flow is not None:
            self.cadence.reported(swept.box)
        calls = Calls.take(self.budget, self.fd_training.take_calls(), int(detected.narrow))
        step_s = timer.elapsed_s()
        self.switch.observe(calls.rd_total, self.clock.step_seconds(calls.rd_total, calls.fd, step_s, calls.narrow),
                            calls.narrow)
        return self.input.record(assemble(
            index, timestamp, decision=decision, prediction=prediction, detected=detected, correction=correction,
            scored=scored, settled=settled, swept=swept, calls=calls, posterior=self.observer.posterior,
            state=self.hysteresis.state, times=timer.times(step_s)))

    def _predict(self, work: np.ndarray, last: Box, dt: float, v_cam: np.ndarray | None, lost: bool) -> Prediction:
        """Where to search, and the prediction the FD's drift is judged against: the search
        starts where the camera moved the last box and goes ``velocity_gain`` of the way
        on to the observer's prediction, the FD's ``fd_velocity_gain`` of the way. While
        LOST the observer only coasts: the search stays at the last box."""
        observer = self.params.observer
        prior = self.observer.predict(dt, v_cam) if observer.use_feedback else None
        center = _search_center(last.center, v_cam, dt, prior, observer.velocity_gain, work)
        searched = last.center if lost else center
        if prior is None:
            return Prediction(searched, searched, last.size, center)
        fd_center = _search_center(last.center, v_cam, dt, prior, observer.fd_velocity_gain, work)
        u_x, u_y, u_s = (float(v) for v in self.observer.u)
        return Prediction(searched, last.center if lost else fd_center, last.size, (prior.cx, prior.cy), prior,
                          (u_x, u_y, u_s))

    def _score(self, work: np.ndarray, correction: Correction, detected: Detected, flow: PointFlow | None,
               unchecked: bool) -> Scored:
        """The quality ``Q_t`` of the corrected box from the detector's confidence, the
        colour histogram and the feature points' retention, and the hysteresis state it
        leads to. An ``unchecked`` frame — LOST, and no RD detection on it — is scored but
        not counted by the hysteresis: the FD still holds the template of before the loss,
        so its doubt says nothing about a target the RD has just found again, and a good
        frame of it would confirm nothing either. Only RD frames bring a lost target back
        (with none in between, as before, when the RD ran on every LOST frame), and none
        whose box lies on another target's (:mod:`hclt_cli.loop.rivals`)."""
        box = correction.box
        retention = self.cadence.settle(self.points, work, box, flow, self.frame_index) if flow is not None else None
        r_f, delta_rf = self.cadence.retention
        h_k = self.histogram.similarity(work, box)
        terms = self.quality.step(correction.c_det, h_k, delta_rf)
        counting = not self.quality.warming_up and not (unchecked and self.params.switching.mode == "hybrid")
        state = self.hysteresis.step(terms.q_inst, counting=counting)
        if detected.choice is Choice.RD and not detected.held:
            self._rd_vouch = terms.c_term
        return Scored(state, terms, h_k, r_f, delta_rf, self._rd_vouch, retention,
                      flow.tracked if flow is not None else 0)

    def _settle(self, work: np.ndarray, last: Box, correction: Correction, detected: Detected, was_lost: bool,
                scored: Scored) -> Settled:
        """NORMAL: the observer takes the box and the FD learns from it — unless it is an
        unproven jump, which is not followed (the last box is reported again and the
        observer coasts); a good frame dates a later loss and adds to the appearance
        reference."""
        p, box, q_inst = self.params, correction.box, scored.terms.q_inst
        hold = "" if was_lost else self._hold(work, box, last, q_inst, detected,
                                               lambda: self.rivals.takes(work, box, last, scored.h_k))
        if was_lost:
            self._restart(work, box, q_inst)
        elif hold:
            if p.observer.use_feedback:
                self.observer.coast()
            self.jumps.held()
            return Settled(last, hold)
        else:
            if p.observer.use_feedback:
                self.observer.update(box, reliable=detected.choice is Choice.RD)
            self.fd_training.learn(self.fd, work, box, detected.choice, q_inst, p.switching, p.hysteresis.theta_bad)
        if q_inst >= p.hysteresis.theta_bad:
            self.reacquire.good(self.frame_index, box, self.observer.velocity)
        if q_inst >= p.hysteresis.theta_good:
            self.appearance.add(scored.h_k)
        if p.observer.output_filtered and p.observer.use_feedback:
            post = self.observer.posterior
            return Settled(box.with_center(post.cx, post.cy).with_diag(post.d))
        return Settled(box)

    def _hold(self, work: np.ndarray, box: Box, last: Box, q_inst: float, detected: Detected,
              rival: Callable[[], bool]) -> str:
        """Why this frame's detection at ``box`` must not move the track from ``last``
        (empty: it may): ``budget``, a doubt the budget gave no RD call; ``jump``, an
        unproven jump; ``rival``, another target's place (``rival()`` says whether it is)."""
        if detected.held:
            return "budget"
        if self.jumps.holds(work, box, last, q_inst, self.params.hysteresis):
            return "jump"
        return "rival" if rival() else ""

    def _settle_lost(self, work: np.ndarray, last: Box, correction: Correction, detected: Detected, was_lost: bool,
                     scored: Scored) -> Settled:
        """LOST: the observer coasts and the recovery looks for the target. The box goes
        where the RD's search went, as it would for the RD alone, unless that is an
        unproven jump; the confidence is 0 either way. An RD detection that proves the
        return ends the loss on its frame, as a recovery's hand-back does."""
        p, box, terms = self.params, correction.box, scored.terms
        if not was_lost:
            self.reacquire.declare(self.recovery, work, self.frame_index, terms.q_inst, p.sweep.use_sweep)
        if p.observer.use_feedback:
            self.observer.coast()
        hold = self._hold(work, box, last, terms.q_inst, detected, lambda: self.rivals.occupied(box))
        held = bool(hold)
        if held:
            self.jumps.held()
        elif (was_lost and detected.choice is Choice.RD
              and self.reacquire.proves_return(work, box, terms.c_term, p.recovery.accept_min)):
            self._restart(work, box, terms.c_term)
            self.hysteresis.reset()
            return Settled(box, recovered=True)
        out = last if held else box
        if self.recovery is None:
            return Settled(out, hold)
        searched = so_far(self.frame_index, out, correction, detected, terms, held)
        found = self.recovery.step(work, searched, self.budget)
        if found is None:
            return Settled(out, hold, recovery=searched)
        self._restart(work, found, searched.q_cand)
        self.hysteresis.reset()
        return Settled(found, hold, recovered=True, recovery=searched)

    def _sweep_step(self, work: np.ndarray, settled: Settled, own_confidence: float) -> Swept:
        """The global sweep while LOST, when there is no distracted search to run it on its
        worker, unless the loss just ended; where it finds a clearly better place that
        passes the appearance proof, tracking restarts there.
        While NORMAL it does not run: a hand-over from a doubtful but not lost track
        traded a partly right box for a look-alike more often than it found the target
        (``docs/design-choices.md``)."""
        box = settled.box
        if settled.recovered or self.hysteresis.state is not TrackState.LOST:
            return Swept(box)
        result = self.reacquire.sweep_step(work, self.frame_index, box, own_confidence, self.budget)
        if result is None or result.found is None:
            return Swept(box, result)
        self._restart(work, result.found, result.q_cand)
        self.hysteresis.reset()
        return Swept(result.found, result, swept=True)

    def _restart(self, work: np.ndarray, box: Box, quality: float) -> None:
        """Tracking resumes at ``box`` (state back to NORMAL or a recovery hand-back),
        confirmed with ``quality``: FD re-initialised there, observer reset, points taken
        afresh, ``Q_t`` restarted from ``quality``."""
        self._rd_vouch = 1.0
        self.fd_training.restart(self.fd, work, box)
        self.reacquire.resume(self.recovery, self.frame_index, box)
        self.observer.reset(box)
        self.jumps.reset()
        self.detection.reset(self.frame_index)
        self.cadence.reset(self.points, work, box, self.frame_index)
        self.quality.restart(quality)
        self.switch.reset()


def _correct(detected: Detected, anchor: tuple[float, float], flow: PointFlow | None, params: HCLTParams) -> Correction:
    """Feedforward correction and drift guard, both on FD detections only: the box moves
    ``η`` of the way to where the point flow says the target went, and a box that still
    strays from ``anchor``, the observer's predicted centre, is put there with the guard's
    low confidence."""
    box, c_det = detected.detection.box, detected.detection.confidence
    if detected.choice is not Choice.FD or detected.held:
        return Correction(box, c_det)
    ff = params.feedforward
    shift = None
    if flow is not None and flow.flow_center is not None:
        cx = (1 - ff.eta) * box.cx + ff.eta * flow.flow_center[0]
        cy = (1 - ff.eta) * box.cy + ff.eta * flow.flow_center[1]
        shift = (cx - box.cx, cy - box.cy)
        box = box.with_center(cx, cy)
    if strays(box, anchor, params):
        return Correction(box.with_center(*anchor), params.drift_guard.c_det_override, shift, True)
    return Correction(box, c_det, shift)


def _search_center(center: tuple[float, float], v_cam: np.ndarray | None, dt: float, prior: ObserverState | None,
                   gain: float, frame: np.ndarray) -> tuple[float, float]:
    """Where the camera moved ``center`` (measured on the background, so it carries none
    of the detector's own drift), then ``gain`` of the way on to the observer's predicted
    centre, ``prior``; inside the frame."""
    base = center
    if v_cam is not None:
        base = (base[0] + float(v_cam[0]) * dt, base[1] + float(v_cam[1]) * dt)
    if prior is not None:
        base = (base[0] + gain * (prior.cx - base[0]), base[1] + gain * (prior.cy - base[1]))
    return _clamp_center(base, frame)


def _clamp_center(center: tuple[float, float], frame: np.ndarray) -> tuple[float, float]:
    h, w = frame.shape[:2]
    return min(max(center[0], 0.0), float(w)), min(max(center[1], 0.0), float(h))
