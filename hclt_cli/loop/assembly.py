"""The per-frame record, built once from what the loop's stages found.

Each stage of a step returns a small frozen result — where it searched, which detector
answered, how the box was corrected, how it scored, how the state settled, what the sweep
did, which calls were made — and :func:`assemble` turns them into the frame's
:class:`~hclt_cli.loop.record.FrameRecord` at the end of the step. The stages decide and
do not know the record's layout; every field of it is written here, in one place — the
recovery's own fields taken from the record it filled (its contract,
:class:`~hclt_cli.loop.loss.Recovery`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from hclt_cli.detectors.base import Detection
from hclt_cli.geometry import Box
from hclt_cli.loop.budget import Cause, RDBudget
from hclt_cli.loop.feedforward import Retention
from hclt_cli.loop.observer import ObserverState
from hclt_cli.loop.quality import QualityTerms, TrackState
from hclt_cli.loop.record import RECOVERY_COLUMNS, FrameRecord
from hclt_cli.loop.stage_times import StageTimes
from hclt_cli.loop.sweep import SweepResult
from hclt_cli.loop.switching import Choice, Decision


@dataclass(frozen=True, slots=True)
class Prediction:
    """Where the step searches, and the prediction the FD's drift is judged against."""

    center: tuple[float, float]
    """Where the RD searches."""
    fd_center: tuple[float, float]
    """Where the FD searches (``fd_velocity_gain`` of the way to the prediction), and the
    RD where it checks an FD's doubt over its narrower region."""
    size: tuple[float, float]
    """The target size the search region is built from (the last box's)."""
    anchor: tuple[float, float]
    """The observer's predicted centre (the search centre, without feedback)."""
    prior: ObserverState | None = None
    """The observer's prediction (None without feedback)."""
    u: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """The control input it applied."""


@dataclass(frozen=True, slots=True)
class Detected:
    """The detection the frame goes on with, and which detector gave it."""

    choice: Choice
    detection: Detection
    reason: str
    """The switch's reason, or ``fallback`` / ``drift`` when an RD detection replaced the FD's."""
    held: bool = False
    """The FD doubted itself and the budget gave no RD call: the detection is the last box."""
    fd_check_iou: float = math.nan
    """Economy RD frames: the IoU of the FD's box, searched too, with the RD's."""
    narrow: bool = False
    """The RD detection was a narrow call (:attr:`ReliableDetector.narrow_region`)."""


@dataclass(frozen=True, slots=True)
class Correction:
    """The detection's box after the feedforward correction and the drift guard."""

    box: Box
    c_det: float
    """The confidence the quality score uses (the guard's override when it caught the box)."""
    ff_shift: tuple[float, float] | None = None
    """How far the point flow moved the box (None: it did not)."""
    drift_guard: bool = False


@dataclass(frozen=True, slots=True)
class Scored:
    """The frame's quality terms and the hysteresis state they led to."""

    state: TrackState
    terms: QualityTerms
    h_k: float
    r_f: float
    delta_rf: float
    rd_vouch: float
    """``clip(c_det/θ_p)`` of the last RD detection the track took."""
    retention: Retention | None = None
    """The feature points' retention, on a frame they ran."""
    points_tracked: int = 0


@dataclass(frozen=True, slots=True)
class Settled:
    """The box the state update chose, and how it came to it."""

    box: Box
    hold: str = ""
    """Why the last box was reported again: ``budget``, ``jump`` or ``rival`` (empty:
    it was not held)."""
    recovered: bool = False
    recovery: FrameRecord | None = None
    """The record the recovery search filled on this frame (None: it did not run)."""

    @property
    def held(self) -> bool:
        return bool(self.hold)


@dataclass(frozen=True, slots=True)
class Swept:
    """The box after the loop's own global sweep, and what it searched."""

    box: Box
    result: SweepResult | None = None
    swept: bool = False
    """Tracking restarted where the sweep found the target."""


@dataclass(frozen=True, slots=True)
class Calls:
    """The detector calls of one step: the RD's by cause, as the budget granted them."""

    rd: Mapping[Cause, int]
    denied: int
    fd: int
    credit: float = math.nan
    """The budget's credit after the step (NaN: no budget)."""
    narrow: int = 0
    """Of the RD calls, the narrow ones (cheaper than a usual call)."""

    @classmethod
    def take(cls, budget: RDBudget, fd_calls: int, narrow: int = 0) -> Calls:
        """The calls ``budget`` counted since it was last asked, ``fd_calls`` and, of the
        RD's, ``narrow``."""
        calls, denied = budget.take_counts()
        return cls(calls, denied, fd_calls, budget.credit if budget.bounded else math.nan, narrow)

    @property
    def rd_total(self) -> int:
        return sum(self.rd.values())


def init_record(frame: int, timestamp: float, box: Box, q_t: float, posterior: ObserverState) -> FrameRecord:
    """The record of the init frame: the given box, fully confident, the observer at rest."""
    return FrameRecord(frame, timestamp, box.x, box.y, box.w, box.h, q_t=q_t, score=1.0, raw_score=1.0,
                       kf_cx=posterior.cx, kf_cy=posterior.cy, kf_d=posterior.d, kf_vx=0.0, kf_vy=0.0, kf_vd=0.0)


def so_far(frame: int, box: Box, correction: Correction, detected: Detected, terms: QualityTerms,
           held: bool) -> FrameRecord:
    """The record a recovery search is handed on LOST frame ``frame``: the box to report
    so far, which detector found it (``held``: none did, the last box is reported again)
    and the frame's confidences, for the search to fill with its own fields."""
    return FrameRecord(frame, x=box.x, y=box.y, w=box.w, h=box.h, detector=detected.choice.value,
                       held=held, score=correction.c_det, raw_score=detected.detection.score,
                       c_term=terms.c_term, q_inst=terms.q_inst)


def assemble(frame: int, timestamp: float, *, decision: Decision, prediction: Prediction, detected: Detected,
             correction: Correction, scored: Scored, settled: Settled, swept: Swept, calls: Calls,
             posterior: ObserverState, state: TrackState, times: StageTimes) -> FrameRecord:
    """The record of one tracked frame from its stages' results; the reported box is the
    sweep's (the last stage), ``posterior`` and ``state`` are the observer's and the
    hysteresis's at the end of the step."""
    prior, terms, retention = prediction.prior, scored.terms, scored.retention
    ff_dx, ff_dy = correction.ff_shift or (0.0, 0.0)
    searched = _searched(settled.recovery, swept.result)
    return FrameRecord(
        frame, timestamp, *swept.box.as_tuple(), state=state.value,
        detector=detected.choice.value, switch_reason=detected.reason, interval=decision.interval,
        rd_calls=calls.rd_total, fd_calls=calls.fd, rd_schedule=calls.rd[Cause.SCHEDULE],
        rd_gate=calls.rd[Cause.GATE], rd_doubt=calls.rd[Cause.DOUBT], rd_drift=calls.rd[Cause.DRIFT],
        rd_lost=calls.rd[Cause.LOST], rd_recovery=calls.rd[Cause.RECOVERY], rd_sweep=calls.rd[Cause.SWEEP],
        rd_handover=calls.rd[Cause.HANDOVER], rd_denied=calls.denied, rd_credit=calls.credit, rd_narrow=calls.narrow,
        fd_check_iou=detected.fd_check_iou, score=correction.c_det, raw_score=detected.detection.score,
        c_term=terms.c_term, h_k=scored.h_k, h_term=terms.h_term, r_f=scored.r_f, delta_rf=scored.delta_rf,
        rf_term=terms.rf_term, q_inst=terms.q_inst, q_t=terms.q_t, rd_vouch=scored.rd_vouch,
        points=retention.m if retention is not None else 0,
        points_avg=retention.m_avg if retention is not None else math.nan, points_tracked=scored.points_tracked,
        feedforward=correction.ff_shift is not None, ff_dx=ff_dx, ff_dy=ff_dy,
        held=detected.held or settled.held, hold=settled.hold or ("budget" if detected.held else ""),
        drift_guard=correction.drift_guard,
        search_cx=prediction.center[0], search_cy=prediction.center[1],
        search_w=prediction.size[0], search_h=prediction.size[1],
        fd_search_cx=prediction.fd_center[0], fd_search_cy=prediction.fd_center[1],
        pred_cx=prior.cx if prior is not None else math.nan, pred_cy=prior.cy if prior is not None else math.nan,
        pred_d=prior.d if prior is not None else math.nan,
        kf_cx=posterior.cx, kf_cy=posterior.cy, kf_d=posterior.d,
        kf_vx=posterior.vcx, kf_vy=posterior.vcy, kf_vd=posterior.vd,
        u_x=prediction.u[0], u_y=prediction.u[1], u_s=prediction.u[2],
        recovery_active=settled.recovery is not None, recovered=settled.recovered, swept=swept.swept,
        t_camera_ms=times.camera, t_predict_ms=times.predict, t_detect_ms=times.detect,
        t_feedforward_ms=times.feedforward, t_quality_ms=times.quality, t_update_ms=times.update,
        t_sweep_ms=times.sweep, t_step_ms=times.step, **searched)


def _searched(recovery: FrameRecord | None, sweep: SweepResult | None) -> dict[str, Any]:
    """The fields of the frame's search for a lost target: the recovery's (which runs the
    sweep on its worker), or the loop's own sweep's; none when neither ran."""
    if recovery is not None:
        return {name: getattr(recovery, name) for name in RECOVERY_COLUMNS}
    if sweep is not None:
        return {"sweep_active": True, "sweep_cx": sweep.center[0], "sweep_cy": sweep.center[1],
                "sweep_side": sweep.side, "sweep_score": sweep.score}
    return {}
