"""The per-frame record: everything the closed loop decided and measured on one frame.

One flat dataclass, so that every log is generated from it — CSV columns, the MCAP state
topic and its JSON schema — and a new field appears in all of them at once. Fields whose
metadata has ``px=True`` are image positions or lengths, reported in the coordinates of
the frame the user gave (the loop may work on a resized copy).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from hclt_cli.geometry import Box
from hclt_cli.loop.quality import TrackState
from hclt_cli.tracking import TrackResult


def px(default: float = math.nan) -> Any:
    """A positional field (scaled back to the input frame's coordinates)."""
    return field(default=default, metadata={"px": True})


@dataclass(slots=True)
class FrameRecord:
    """One frame of HCLT; times are milliseconds."""

    frame: int
    """Index of the frame in the source (0 = the init frame)."""
    timestamp: float = math.nan
    """Source timestamp in seconds (capture time live, index / fps for files)."""
    x: float = px()
    y: float = px()
    w: float = px()
    h: float = px()
    state: str = "NORMAL"
    """NORMAL or LOST (hysteresis on ``Q_inst``)."""
    detector: str = "init"
    """RD, FD, or init."""
    switch_reason: str = ""
    """Why the switch chose it: schedule, economy, share, gate, cap, mode, budget (the RD
    was wanted and the budget refused it); fallback (the FD doubted its detection) or
    drift (it strayed from the prediction) when an RD detection replaced the FD's on the
    same frame."""
    interval: int = 1
    """Current interleaving N (one RD frame every N)."""
    rd_calls: int = 0
    """RD calls made on this frame, every cause counted (the ``rd_<cause>`` columns)."""
    fd_calls: int = 0
    """FD calls made on this frame (its detection, the economy's check on an RD frame)."""
    rd_schedule: int = 0
    """RD calls the switch's schedule made (:class:`~hclt_cli.loop.budget.Cause`)."""
    rd_gate: int = 0
    """RD calls the quality gate made."""
    rd_doubt: int = 0
    """RD calls that replaced an FD detection that doubted itself."""
    rd_drift: int = 0
    """RD calls that replaced an FD box the drift guard caught."""
    rd_lost: int = 0
    """RD calls of the loop's own search while LOST."""
    rd_recovery: int = 0
    """RD calls verifying distracted-search candidates."""
    rd_sweep: int = 0
    """RD calls searching sweep tiles."""
    rd_handover: int = 0
    """RD calls proving a hand-over (a sweep find or a recovered candidate) on this frame."""
    rd_denied: int = 0
    """RD calls asked for on this frame that the budget refused."""
    rd_narrow: int = 0
    """Of ``rd_calls``, those over the RD's narrower region (an FD's doubt checked where
    the FD searched), which cost less than a usual call."""
    rd_credit: float = math.nan
    """The budget's credit after this frame, in RD calls (NaN: no budget)."""
    fd_check_iou: float = math.nan
    """Economy schedule, RD frames: IoU of the FD's box, searched on the same frame, with
    the RD's (the FD *agrees* at ``agree_iou`` or more)."""
    score: float = math.nan
    """``c_det`` as used by the quality score: the detector's calibrated confidence (0.3
    on a drift-guarded frame)."""
    raw_score: float = math.nan
    """The detector's own raw peak score."""
    c_term: float = math.nan
    h_k: float = math.nan
    h_term: float = math.nan
    r_f: float = math.nan
    delta_rf: float = math.nan
    rf_term: float = math.nan
    q_inst: float = math.nan
    q_t: float = math.nan
    rd_vouch: float = 1.0
    """``clip(c_det/θ_p)`` of the last RD detection the track took (1 at init and after a
    hand-back): how sure the RD last was of the track, which bounds the confidence
    reported on the FD frames after it."""
    points: int = 0
    """``M``: feature points that survived LK and landed in the box."""
    points_avg: float = math.nan
    """``M_avg`` over the last K frames."""
    points_tracked: int = 0
    """Points followed by LK before the inside-the-box test."""
    feedforward: bool = False
    """The FD box was corrected by the point flow."""
    ff_dx: float = px(0.0)
    ff_dy: float = px(0.0)
    held: bool = False
    """The last box was reported again (:attr:`hold` says why)."""
    hold: str = ""
    """Why the box was held: ``budget``, an FD detection that doubted itself on a frame
    the budget gave no RD call; ``jump``, an unproven jump (``hysteresis.prove_jumps``);
    ``rival``, another target's place (:mod:`hclt_cli.loop.rivals`). Empty when it was not."""
    drift_guard: bool = False
    """The FD centre was too far from the prediction and was replaced by it."""
    search_cx: float = px()
    search_cy: float = px()
    search_w: float = px()
    """Target size the search region was built from (the region is the detector's own
    multiple of it)."""
    search_h: float = px()
    fd_search_cx: float = px()
    """Where the FD's search was centred on an FD frame: ``observer.fd_velocity_gain`` of
    the way from the last box to the observer's prediction, where the RD searches at
    ``search_cx``/``search_cy`` (the same point without a prediction)."""
    fd_search_cy: float = px()
    pred_cx: float = px()
    pred_cy: float = px()
    pred_d: float = px()
    kf_cx: float = px()
    kf_cy: float = px()
    kf_d: float = px()
    kf_vx: float = px()
    kf_vy: float = px()
    kf_vd: float = px()
    u_x: float = px(0.0)
    """Control input (change of camera-induced image velocity), px/frame."""
    u_y: float = px(0.0)
    u_s: float = px(0.0)
    recovery_active: bool = False
    """A recovery search is running (state LOST)."""
    recovered: bool = False
    """The loss ended on this frame with a proven re-detection: a recovery hand-back, or
    the loop's own RD search passing the same proof."""
    fan_cx: float = px()
    """Apex of the recovery fan (the predicted position ``p_loss + v_loss·k``)."""
    fan_cy: float = px()
    fan_theta: float = math.nan
    """Direction of the fan (radians, image axes: x right, y down)."""
    fan_half_angle: float = math.nan
    """``α_k`` (radians)."""
    fan_radius: float = px()
    """``R_k``."""
    fan_whole_image: bool = False
    """The search covers the whole frame."""
    candidates_tried: int = 0
    """Clusters the RD has verified since the loss."""
    cand_x: float = px()
    """Centre of the last candidate verified (in the buffered frame it came from)."""
    cand_y: float = px()
    q_cand: float = math.nan
    """``Q_cand`` of the last candidate."""
    best_q_cand: float = math.nan
    """Best ``Q_cand`` since the loss."""
    recovery_failures: int = 0
    """Errors inside the search so far (each restarts it)."""
    sweep_active: bool = False
    """The global sweep searched a tile this frame (the target is LOST)."""
    sweep_cx: float = px()
    """Centre of that tile."""
    sweep_cy: float = px()
    sweep_side: float = px()
    """Side of the square the RD searched there."""
    sweep_score: float = math.nan
    """The confidence of the RD's best detection in that tile."""
    swept: bool = False
    """This frame's box came from the sweep: tracking restarted there."""
    t_camera_ms: float = 0.0
    t_predict_ms: float = 0.0
    t_detect_ms: float = 0.0
    t_feedforward_ms: float = 0.0
    t_quality_ms: float = 0.0
    t_update_ms: float = 0.0
    t_sweep_ms: float = 0.0
    t_step_ms: float = 0.0
    """The whole loop step (the tracker's share of the frame time)."""

    @property
    def box(self) -> Box:
        return Box(self.x, self.y, self.w, self.h)

    @property
    def confidence(self) -> float:
        """Confidence for long-term evaluation: ``Q_t``, never above what the last RD
        detection vouched for (``rd_vouch``: the FD's own confidence is its agreement
        with a template the RD gave it, not evidence that the target is still there), and
        0 while LOST."""
        return 0.0 if self.state == "LOST" else min(self.q_t, self.rd_vouch)

    def result(self) -> TrackResult[FrameRecord]:
        """The answer this record gives, as every tracker answers: its box, its confidence,
        LOST as ``lost``, itself as ``record``."""
        return TrackResult(self.box, self.confidence, self.t_step_ms / 1000.0, record=self,
                           lost=TrackState(self.state) is TrackState.LOST)

    def scaled(self, factor: float) -> FrameRecord:
        """A copy with every positional field multiplied by ``factor``."""
        if factor == 1.0:
            return self
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        for f in POSITIONAL:
            values[f] = values[f] * factor
        return FrameRecord(**values)


POSITIONAL = tuple(f.name for f in dataclasses.fields(FrameRecord) if f.metadata.get("px"))
COLUMNS = tuple(f.name for f in dataclasses.fields(FrameRecord))
CALL_COLUMNS = ("rd_calls", "fd_calls", "rd_schedule", "rd_gate", "rd_doubt", "rd_drift", "rd_lost", "rd_recovery",
                "rd_sweep", "rd_handover", "rd_denied", "rd_narrow")
"""The detector-call counts of a frame: what it cost, in calls, and why."""
DECISION_COLUMNS = tuple(c for c in COLUMNS if not (c.startswith("t_") and c.endswith("_ms")))
"""Every field but the wall-clock stage times: what the loop saw and decided, which is the
same on every run of a modelled clock (an evaluation's stored records)."""
RECOVERY_COLUMNS = ("fan_cx", "fan_cy", "fan_theta", "fan_half_angle", "fan_radius", "fan_whole_image",
                    "candidates_tried", "cand_x", "cand_y", "q_cand", "best_q_cand", "recovery_failures",
                    "sweep_active", "sweep_cx", "sweep_cy", "sweep_side", "sweep_score")
"""The fields a recovery search fills on a LOST frame (:class:`~hclt_cli.loop.loss.Recovery`):
its fan, its candidates, its failures, and the sweep's tile when the sweep runs on its
worker."""
