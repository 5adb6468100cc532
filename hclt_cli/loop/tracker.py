"""The HCLT per-frame closed loop (paper Algorithm 1, with its formulas repaired).

For each frame: predict with the observer (feedback) → choose RD or FD (switching) →
detect around the predicted centre → follow the feature points (feedforward) and, on FD
frames, correct the box by their flow and apply the drift guard → score the quality and
step the LOST/NORMAL state machine → update the observer (or coast, while LOST) and
re-train the FD from RD boxes → emit a :class:`FrameRecord`.

The loop knows nothing of files, terminals or threads: frames come in, records go out.
Recovery (the distracted search) plugs in through :class:`Recovery`; with none, a LOST
target is re-acquired only when the detector finds it again around the coasting
prediction.
"""

from __future__ import annotations

import math

import numpy as np

from hclt_cli.detectors.base import Detection, FastDetector, Frame, ReliableDetector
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
)
from hclt_cli.loop.budget import Cause, RDBudget
from hclt_cli.loop.camera_motion import CameraMotion
from hclt_cli.loop.clock import Clock, MeasuredClock
from hclt_cli.loop.fd_training import FDTraining
from hclt_cli.loop.feedforward import FeaturePoints, PointFlow
from hclt_cli.loop.input_scale import InputScale
from hclt_cli.loop.loss import LossInfo, Recovery
from hclt_cli.loop.observer import TrackingStateObserver
from hclt_cli.loop.point_cadence import PointCadence
from hclt_cli.loop.quality import AppearanceReference, HistogramSimilarity, Hysteresis, QualityScore, TrackState
from hclt_cli.loop.record import FrameRecord
from hclt_cli.loop.stage_times import StageTimer
from hclt_cli.loop.sweep import GlobalSweep
from hclt_cli.loop.switching import Choice, Decision, Switch
from hclt_cli.loop.warmup import warm_up
from hclt_cli.params import HCLTParams
from hclt_cli.tracking import TrackResult


class HCLTracker:
    """Hybrid Closed-Loop Tracker over one RD and one FD.

    Also a :class:`hclt_cli.tracking.Tracker` (``init`` / ``track``), so ``hclt eval``
    scores it beside the plain detectors; ``track`` returns ``Q_t`` as the confidence,
    0 while LOST.
    """

    def __init__(self, rd: ReliableDetector, fd: FastDetector, params: HCLTParams, recovery: Recovery | None = None,
                 name: str | None = None, clock: Clock | None = None, budget: RDBudget | None = None) -> None:
        self.rd, self.fd, self.params = rd, fd, params
        self.recovery = recovery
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
        self.sweep = (GlobalSweep(rd, params.sweep, params.quality.theta_p)
                      if params.sweep.use_sweep and recovery is None else None)
        """The loop's own global sweep, while LOST, when there is no distracted search to
        run it on its worker."""
        self._init_size: tuple[float, float] = (0.0, 0.0)
        """The target size at init, which the sweep searches with."""
        self.input = InputScale(params.runtime.input_scale)
        """The loop works on frames resized by ``runtime.input_scale`` (:mod:`hclt_cli.loop.input_scale`)."""
        self.box: Box | None = None
        """Last reported box, in working (scaled) coordinates."""
        self.frame_index = 0
        self.loss: LossInfo | None = None
        self.fd_training = FDTraining()
        """When the FD learns from the track, and its calls (:mod:`hclt_cli.loop.fd_training`)."""
        self.cadence = PointCadence()
        """When the points run, and what holds in between (:mod:`hclt_cli.loop.point_cadence`)."""
        self._doubt = False
        """The last frame was bad or held: a jump now must prove itself."""
        self._rd_frame = 0
        """The last frame on which the RD gave the track its box."""
        self._last_good: tuple[int, Box, tuple[float, float]] | None = None
        """(frame, box, velocity) of the last frame that was not bad: where a loss is
        taken to have happened."""
        self._rd_vouch = 1.0
        """``clip(c_det/θ_p)`` of the last RD detection the track took (the record's ``rd_vouch``)."""

    # -- Tracker protocol ---------------------------------------------------------------

    def init(self, frame: Frame, box: Box, frame_index: int = 0, timestamp: float = math.nan) -> FrameRecord:
        work = self.input.frame(frame)
        box = self.input.box(box)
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
        self._init_size = box.size
        if self.sweep is not None:
            self.sweep.reset(box.size)
        warm_up(self.rd, self.fd, work, box, self.clock, self.switch)
        self._rd_vouch = 1.0
        self.fd_training.reset()
        self.box, self.frame_index, self.loss = box, frame_index, None
        self._rd_frame = frame_index
        self._doubt = False
        self._last_good = (frame_index, box, (0.0, 0.0))
        return self.input.record(init_record(frame_index, timestamp, box, self.quality.q_t, self.observer.posterior))

    def close(self) -> None:
        """Stop the recovery worker, if any (idempotent)."""
        if self.recovery is not None:
            self.recovery.close()

    def track(self, frame: Frame) -> TrackResult:
        record = self.step(frame)
        return TrackResult(record.box, record.confidence, record.t_step_ms / 1000.0, {"record": record})

    # -- the loop ------------------------------------------------------------------------

    def step(self, frame: Frame, frame_index: int | None = None, timestamp: float = math.nan) -> FrameRecord:
        """Track one frame; ``frame_index`` (default: previous + 1) gives the time step
        ``Δt`` in frames, which exceeds 1 when a live sampler dropped frames.

        The stages run in the paper's order, each timed into the record: camera motion,
        the observer's prediction, the switch and the chosen detector, the feature-point
        correction, the quality score and hysteresis, the state update, the sweep."""
        assert self.box is not None, "init() first"
        timer = StageTimer()
        index = self.frame_index + 1 if frame_index is None else frame_index
        dt = float(max(index - self.frame_index, 1))
        self.frame_index = index
        work = self.input.frame(frame)
        lost = self.hysteresis.state is TrackState.LOST

        with timer.stage("camera"):
            v_cam = self.camera.estimate(work, self.box, dt) if self.params.observer.camera_motion else None

        with timer.stage("predict"):
            prediction = self._predict(work, dt, v_cam, lost)

        decision = self.switch.choose(self.quality.q_t, lost)

        with timer.stage("detect"):
            detected = self._detect(work, decision, prediction, lost)

        with timer.stage("feedforward"):
            flow = self.cadence.follow(self.points, work, index, prediction.center, self.params.feedforward)
            correction = self._correct(detected, prediction.anchor, flow)

        with timer.stage("quality"):
            scored = self._score(work, correction, detected, flow, index, lost and detected.choice is not Choice.RD)

        with timer.stage("update"):
            settled = self._settle_state(work, correction, detected, lost, scored)

        with timer.stage("sweep"):
            swept = self._sweep_step(work, settled, correction.c_det)

        self.box = swept.box
        if flow is not None:
            self.cadence.reported(swept.box)
        calls = Calls.take(self.budget, self.fd_training.take_calls())
        step_s = timer.elapsed_s()
        self.switch.observe(calls.rd_total, self.clock.step_seconds(calls.rd_total, calls.fd, step_s))
        record = assemble(index, timestamp, decision=decision, prediction=prediction, detected=detected,
                          correction=correction, scored=scored, settled=settled, swept=swept, calls=calls,
                          posterior=self.observer.posterior, state=self.hysteresis.state, times=timer.times(step_s))
        return self.input.record(record)

    def _predict(self, work: np.ndarray, dt: float, v_cam: np.ndarray | None, lost: bool) -> Prediction:
        """Where to search, and the prediction the FD's drift is judged against.

        The search starts where the camera moved the last box (measured on the
        background, so it carries none of the detector's own drift), and goes
        ``velocity_gain`` of the way on to the observer's prediction. While LOST the
        observer only coasts: the search stays at the last box."""
        assert self.box is not None
        observer = self.params.observer
        base = self.box.center
        if v_cam is not None:
            base = (base[0] + float(v_cam[0]) * dt, base[1] + float(v_cam[1]) * dt)
        if not observer.use_feedback:
            center = _clamp_center(base, work)
            return Prediction(self.box.center if lost else center, self.box.size, center)
        prior = self.observer.predict(dt, v_cam)
        g = observer.velocity_gain
        center = _clamp_center((base[0] + g * (prior.cx - base[0]), base[1] + g * (prior.cy - base[1])), work)
        u_x, u_y, u_s = (float(v) for v in self.observer.u)
        return Prediction(self.box.center if lost else center, self.box.size, (prior.cx, prior.cy), prior,
                          (u_x, u_y, u_s))

    def _score(self, work: np.ndarray, correction: Correction, detected: Detected, flow: PointFlow | None,
               index: int, unchecked: bool) -> Scored:
        """The quality ``Q_t`` of the corrected box from the detector's confidence, the
        colour histogram and the feature points' retention, and the hysteresis state it
        leads to. An ``unchecked`` frame — LOST, and no RD detection on it — is scored but
        not counted by the hysteresis: the FD still holds the template of before the loss,
        so its doubt says nothing about a target the RD has just found again, and a good
        frame of it would confirm nothing either. Only RD frames bring a lost target back
        (with none in between, as before, when the RD ran on every LOST frame)."""
        box = correction.box
        retention = self.cadence.settle(self.points, work, box, flow, index) if flow is not None else None
        r_f, delta_rf = self.cadence.retention
        h_k = self.histogram.similarity(work, box)
        terms = self.quality.step(correction.c_det, h_k, delta_rf)
        counting = not self.quality.warming_up and not (unchecked and self.params.switching.mode == "hybrid")
        state = self.hysteresis.step(terms.q_inst, counting=counting)
        if detected.choice is Choice.RD and not detected.held:
            self._rd_vouch = terms.c_term
        return Scored(state, terms, h_k, r_f, delta_rf, self._rd_vouch, retention,
                      flow.tracked if flow is not None else 0)

    def _detect(self, work: np.ndarray, decision: Decision, prediction: Prediction, lost: bool) -> Detected:
        """Run the detector the switch chose.

        An FD detection that doubts itself (confidence below ``fd_fallback_score``) or, in
        the economy schedule, strays from the prediction (the drift guard) is replaced by
        an RD detection on the same frame, where the budget grants one. Where it does
        not, a stray box is caught by the drift guard, as in the paper, and a doubtful one
        does not move the track: the last box is reported again (``held``) with the
        FD's low confidence, so the quality falls as it should, and the observer coasts.
        Followed, a doubtful FD box on a frame the RD did not check was where budgeted
        runs lost their targets: the FD settles on the background, confident again a frame
        later, and the next RD search starts from there. On an economy RD frame the FD
        searches too, and whether its box agreed with the RD's sets how long the next FD
        run may be (only after an FD run: there is nothing to judge after an RD frame)."""
        sw = self.params.switching
        center, size = prediction.center, prediction.size
        if decision.choice is Choice.FD:
            det = self.fd_training.detect(self.fd, work, center, size)
            stray = self.switch.economy and self._strays(det.box, prediction.anchor)
            if det.confidence >= sw.fd_fallback_score and not stray:
                return Detected(Choice.FD, det, decision.reason)
            replaced = self.budget.grant(Cause.LOST if lost else Cause.DRIFT if stray else Cause.DOUBT)
            self.switch.fallback(replaced)
            if not replaced:
                if not stray:
                    assert self.box is not None
                    return Detected(Choice.FD, Detection(self.box, det.score, det.confidence), decision.reason,
                                    held=True)
                return Detected(Choice.FD, det, decision.reason)
            det = self.rd.detect(work, center, size, elapsed=self._rd_elapsed())
            self.switch.vouch(det.confidence >= sw.fd_fallback_score)
            return Detected(Choice.RD, det, "drift" if stray else "fallback")
        elapsed = self._rd_elapsed()
        det = self.rd.detect(work, center, size, elapsed=elapsed)
        self.switch.vouch(det.confidence >= sw.fd_fallback_score)
        if not self.switch.economy or elapsed == 1 or lost or self.switch.gated:
            return Detected(Choice.RD, det, decision.reason)
        check = self.fd_training.detect(self.fd, work, center, size)
        iou = check.box.iou(det.box)
        self.switch.agreement(iou >= sw.agree_iou)
        return Detected(Choice.RD, det, decision.reason, fd_check_iou=iou)

    def _rd_elapsed(self) -> int:
        """Frames since the RD last gave the track its size (its size smoothing catches up
        on them); from now on, this frame."""
        elapsed = max(self.frame_index - self._rd_frame, 1)
        self._rd_frame = self.frame_index
        return elapsed

    def _strays(self, box: Box, anchor: tuple[float, float]) -> bool:
        """The drift guard's test: ``box`` is more than ``γ`` diagonals from ``anchor``,
        the observer's prediction (never, without feedback)."""
        guard = self.params.drift_guard
        return self.params.observer.use_feedback and math.dist(box.center, anchor) > guard.gamma * box.diag

    def _correct(self, detected: Detected, anchor: tuple[float, float], flow: PointFlow | None) -> Correction:
        """Feedforward correction and drift guard, both on FD detections only; the guard
        measures the FD centre against ``anchor``, the observer's predicted centre."""
        box, c_det = detected.detection.box, detected.detection.confidence
        if detected.choice is not Choice.FD or detected.held:
            return Correction(box, c_det)
        ff = self.params.feedforward
        shift = None
        if flow is not None and flow.flow_center is not None:
            cx = (1 - ff.eta) * box.cx + ff.eta * flow.flow_center[0]
            cy = (1 - ff.eta) * box.cy + ff.eta * flow.flow_center[1]
            shift = (cx - box.cx, cy - box.cy)
            box = box.with_center(cx, cy)
        if self._strays(box, anchor):
            return Correction(box.with_center(*anchor), self.params.drift_guard.c_det_override, shift, True)
        return Correction(box, c_det, shift)

    def _settle_state(self, work: np.ndarray, correction: Correction, detected: Detected, was_lost: bool,
                      scored: Scored) -> Settled:
        """Observer update or coast, FD re-training, recovery: the box to report."""
        p = self.params
        box, choice, q_inst = correction.box, detected.choice, scored.terms.q_inst
        assert self.box is not None
        if scored.state is TrackState.NORMAL:
            if was_lost:
                self._restart(work, box, q_inst)
            elif detected.held or self._holds(work, box, q_inst):
                if p.observer.use_feedback:
                    self.observer.coast()
                self._doubt = True
                return Settled(self.box, held=True)
            else:
                if p.observer.use_feedback:
                    self.observer.update(box, reliable=choice is Choice.RD)
                self.fd_training.learn(self.fd, work, box, choice, q_inst, p.switching, p.hysteresis.theta_bad)
            if q_inst >= p.hysteresis.theta_bad:
                self._last_good = (self.frame_index, box, self.observer.velocity)
            if q_inst >= p.hysteresis.theta_good:
                self.appearance.add(scored.h_k)
            if p.observer.output_filtered and p.observer.use_feedback:
                post = self.observer.posterior
                return Settled(box.with_center(post.cx, post.cy).with_diag(post.d))
            return Settled(box)

        # LOST: the observer coasts and the recovery looks for the target. The box goes
        # where the RD's search went, as it would for the RD alone, unless that is an
        # unproven jump (_holds); the confidence is 0 either way.
        if not was_lost:
            assert self._last_good is not None
            frame, last, velocity = self._last_good
            since = self.frame_index - frame
            self.loss = LossInfo(frame, last, velocity, q_inst, since,
                                 self._init_size if p.sweep.use_sweep else None,
                                 self.appearance.test(self.histogram),
                                 self.appearance.test(self.histogram, SCREEN_SHARE * self.appearance.ratio))
            if self.recovery is not None:
                self.recovery.start(work, self.loss)
        assert self.loss is not None
        if p.observer.use_feedback:
            self.observer.coast()
        out, held = box, False
        if detected.held or self._holds(work, box, q_inst):
            out, held = self.box, True
            self._doubt = True
        elif was_lost and choice is Choice.RD and self._proves_return(work, box, scored.terms.c_term):
            self._restart(work, box, scored.terms.c_term)
            self.hysteresis.reset()
            return Settled(box, recovered=True)
        if self.recovery is None:
            return Settled(out, held)
        searched = FrameRecord(self.frame_index, x=out.x, y=out.y, w=out.w, h=out.h, score=correction.c_det,
                               raw_score=detected.detection.score, q_inst=q_inst)
        found = self.recovery.step(work, searched, self.budget)
        if found is None:
            return Settled(out, held, recovery=searched)
        self._restart(work, found, searched.q_cand)
        self.hysteresis.reset()
        return Settled(found, held, recovered=True, recovery=searched)

    def _proves_return(self, work: np.ndarray, box: Box, c_term: float) -> bool:
        """Whether the loop's own RD search on a LOST frame found the target back as surely
        as a recovery hand-back must (``Q_cand = clip(c_det/θ_p)`` at least
        ``accept_min``, and the loss's appearance proof): the loss then ends on this
        frame. The hysteresis would wait for ``M_good`` good frames, and with the RD on a
        share of the frames only, that wait kept the track LOST over a visible target for
        many frames; the proof asks as much of one frame as a hand-over does."""
        assert self.loss is not None
        check = self.loss.looks_like_target
        return c_term >= self.params.recovery.accept_min and (check is None or check(work, box))

    def _holds(self, work: np.ndarray, box: Box, q_inst: float) -> bool:
        """``hysteresis.prove_jumps``: whether this frame's detection must not move the track.
        After a bad or held frame, a detection that jumps more than a diagonal from the
        last box is not followed when it is bad too (a guess elsewhere) or fails the
        appearance proof (a look-alike the RD found while the target was away). Anything
        else is followed, as the RD alone would follow it."""
        p = self.params
        bad = q_inst < p.hysteresis.theta_bad
        doubt, self._doubt = self._doubt, bad
        if not p.hysteresis.prove_jumps:
            return False
        assert self.box is not None
        if not doubt or math.dist(box.center, self.box.center) <= self.box.diag:
            return False
        return bad or not self.appearance.test(self.histogram)(work, box)

    def _sweep_step(self, work: np.ndarray, settled: Settled, own_confidence: float) -> Swept:
        """The global sweep while LOST, when there is no distracted search to run it on its
        worker, unless the loss just ended; where it finds a clearly better place that
        passes the appearance proof, tracking restarts there.
        While NORMAL it does not run: a hand-over from a doubtful but not lost track
        traded a partly right box for a look-alike more often than it found the target
        (``docs/design-choices.md``)."""
        box = settled.box
        if self.sweep is None or settled.recovered or self.hysteresis.state is not TrackState.LOST:
            return Swept(box)
        result = self.sweep.step(work, box, own_confidence, self.appearance.test(self.histogram), self.budget)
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
        if self.sweep is not None:
            self.sweep.stop()
        self.observer.reset(box)
        self._last_good = (self.frame_index, box, (0.0, 0.0))
        self._doubt = False
        self._rd_frame = self.frame_index
        self.cadence.reset(self.points, work, box, self.frame_index)
        self.quality.restart(quality)
        self.switch.reset()
        if self.recovery is not None:
            self.recovery.stop()
        self.loss = None


SCREEN_SHARE = 0.5
"""The share of the hand-over's appearance proof a recovery candidate must show before
the RD is called on it: a centroid's box is placed less exactly than the RD's, so the
screen asks half as much of it as the proof asks of the RD's box."""


def _clamp_center(center: tuple[float, float], frame: np.ndarray) -> tuple[float, float]:
    h, w = frame.shape[:2]
    return min(max(center[0], 0.0), float(w)), min(max(center[1], 0.0), float(h))
