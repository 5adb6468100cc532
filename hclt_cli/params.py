"""Every tunable value of HCLT, in one place, with the paper's defaults.

The defaults are Table 1 of the paper (Wei, Li, Lu, Electronics 2026) where it gives one;
the values the paper leaves open carry the choice made here and the reason
(``docs/design-choices.md``). Each field's docstring says what raising or lowering it does to the
result. A device profile (``hclt_cli/profiles/<name>.toml``) overrides any of them, and
``--param name=value`` overrides the profile. Names are unique across the groups, so one
name identifies a value everywhere: in code, in profile files, on the command line and in
the logs (``quality.beta`` and ``beta`` name the same field).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import numbers
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar

from hclt_cli.errors import ConfigError
from hclt_cli.runtime.config import BACKENDS, NPU_CORES, NpuCores, RuntimeConfig

_NPU_CORES = NpuCores()
"""The per-role NPU core defaults, whose one home is :class:`NpuCores`."""


def bounded(default: Any, *, low: float | None = None, high: float | None = None,
            low_open: bool = False, high_open: bool = False) -> Any:
    """A parameter's default and the range it must lie in, declared beside it: the one
    place :func:`check_ranges` (every parameter group, whatever set the value) and
    ``hclt params`` read it from."""
    return field(default=default, metadata={"range": (low, high, low_open, high_open)})


def range_text(f: dataclasses.Field[Any]) -> str:
    """``"0 ≤ x < 1"`` style text of a field's range ('' when it has none)."""
    bounds = f.metadata.get("range")
    if bounds is None:
        return ""
    low, high, low_open, high_open = bounds
    text = f.name
    if low is not None:
        text = f"{low:g} {'<' if low_open else '≤'} {text}"
    if high is not None:
        text = f"{text} {'<' if high_open else '≤'} {high:g}"
    return text


_FIELD_TYPES: dict[type, dict[str, Any]] = {}
"""Each group's resolved field annotations, made once (the annotations are text here)."""


def _field_types(cls: type) -> dict[str, Any]:
    if cls not in _FIELD_TYPES:
        _FIELD_TYPES[cls] = typing.get_type_hints(cls)
    return _FIELD_TYPES[cls]


def _truth(value: Any) -> bool:
    """A truth value: Python's, or numpy's (``np.True_``, told by its dtype, so that this
    module loads without numpy)."""
    return isinstance(value, bool) or getattr(getattr(value, "dtype", None), "kind", None) == "b"


def _is(value: Any, kind: Any) -> bool:
    """Whether ``value`` is a value of the annotation ``kind``: a float field takes any real
    number, an int field a whole one, and neither a truth value; a tuple field a tuple of
    its items' types; a group field an object of its group."""
    if kind is bool:
        return _truth(value)
    if _truth(value):
        return False
    if kind is float:
        return isinstance(value, numbers.Real)
    if kind is int:
        return isinstance(value, numbers.Integral)
    if typing.get_origin(kind) is tuple:
        items = typing.get_args(kind)
        return isinstance(value, tuple) and len(value) == len(items) and all(map(_is, value, items))
    return isinstance(value, kind) if isinstance(kind, type) else True


def check_types(group: Any) -> None:
    """Raise :class:`ConfigError` for the first field of ``group`` whose value is not of
    its declared type: an object made in Python is checked as a value given by name is
    (``SwitchingParams(rd_budget="x")``, ``HysteresisParams(n_bad=2.5)``,
    ``HCLTParams(quality=5)``), not found out later by what fails on it."""
    for name, kind in _field_types(type(group)).items():
        if name in group.__dataclass_fields__ and not _is(getattr(group, name), kind):
            shown = kind.__name__ if isinstance(kind, type) else str(kind)
            raise ConfigError(f"{type(group).__name__}.{name} = {getattr(group, name)!r}: expected {shown}")


def check_ranges(group: Any) -> None:
    """Raise :class:`ConfigError` for the first field of ``group`` outside its range."""
    for f in fields(group):
        bounds = f.metadata.get("range")
        if bounds is None:
            continue
        value = getattr(group, f.name)
        low, high, low_open, high_open = bounds
        bad = (not math.isfinite(value)
               or (low is not None and (value < low or (low_open and value == low)))
               or (high is not None and (value > high or (high_open and value == high))))
        if bad:
            raise ConfigError(f"{f.name} = {value:g} is out of range: need {range_text(f)}")


class ParamGroup:
    """Base of the parameter groups: their ranges are checked on construction."""

    __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]
    """Every group is a dataclass; declared so that type checkers let ``fields()`` read one."""

    def __post_init__(self) -> None:
        check_types(self)
        check_ranges(self)


@dataclass(frozen=True)
class QualityParams(ParamGroup):
    """Quality score ``Q_inst`` / ``Q_t`` (paper §3.4.1, eq. for Q_inst; Table 1)."""

    beta: float = bounded(0.80, low=0.0, high=1.0, high_open=True)
    """EMA factor of ``Q_t = β·Q_{t−1} + (1−β)·Q_inst``. Higher: smoother ``Q_t``, slower to
    react to a loss (β = 0.8 is a window of about 5 frames)."""
    theta_p: float = bounded(0.6, low=0.0, high=1.0, low_open=True)
    """Detector peak that counts as full confidence: ``clip(c_det/θ_p, 0, 1)``. Lower makes
    weak peaks count as good."""
    lam: float = bounded(0.5, low=0.0)
    """Penalty strength λ for losing feature points, ``exp(λ·min(Δr_f, 0))``. Higher: a
    drop in tracked points pulls the quality down harder."""
    rf_window: int = bounded(15, low=1, high=10000)
    """K, frames in the sliding mean ``M_avg`` of tracked-point counts."""
    rf_lookback: int = bounded(10, low=1, high=10000)
    """τ_r, look-back of ``Δr_f = r_f(k) − r_f(k−τ_r)``. Longer catches slower losses."""
    warmup_frames: int = bounded(20, low=0, high=100000)
    """Frames after init during which ``Q_t ≥ warmup_floor`` and the LOST/NORMAL state
    machine does not count bad frames (the templates and ``M_avg`` are still settling)."""
    warmup_floor: float = bounded(0.9, low=0.0, high=1.0)
    """Lower bound on ``Q_t`` during warm-up."""
    q0: float = bounded(1.0, low=0.0, high=1.0)
    """``Q_0``: the quality at init."""
    handover_similarity: float = bounded(0.6, low=0.0, high=1.0)
    """A hand-over (the sweep or the recovery moving the track) must show at least this
    share of the ``H_k`` that the target showed on the track's confident frames
    (:class:`~hclt_cli.loop.quality.AppearanceReference`): a similar object that the RD
    scores as high as the target rarely matches its colours as well. Higher refuses more
    distractors and more true returns under changed light; 0 turns the proof off."""
    hist_bins: tuple[int, int, int] = (8, 8, 4)
    """HSV histogram bins (H, S, V) for ``H_k``, the Bhattacharyya similarity of the box to
    the initial template (paper leaves the space open). V is kept so that gray and thermal
    frames, whose H and S are 0, still compare; coarse bins tolerate lighting change."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if len(self.hist_bins) != 3 or not all(1 <= b <= 256 for b in self.hist_bins):
            raise ConfigError(f"hist_bins must be three bin counts from 1 to 256, got {self.hist_bins}")


@dataclass(frozen=True)
class HysteresisParams(ParamGroup):
    """LOST/NORMAL state machine on ``Q_inst`` (paper §3.4.1; Table 1)."""

    theta_bad: float = bounded(0.30, low=0.0, high=1.0)
    """``Q_inst`` below this is a bad frame. Higher declares LOST sooner."""
    theta_good: float = bounded(0.50, low=0.0, high=1.0)
    """``Q_inst`` at or above this is a good frame while LOST."""
    n_bad: int = bounded(8, low=1, high=100000)
    """Consecutive bad frames that enter LOST. Lower reacts faster but flickers."""
    m_good: int = bounded(3, low=1, high=100000)
    """Consecutive good frames that leave LOST."""
    prove_jumps: bool = True
    """After a bad frame (``Q_inst < θ_bad``: the target hidden, gone or blurred), a
    detection more than one box diagonal from the last box must prove itself before it
    moves the track: it must be good, and pass the appearance proof
    (``handover_similarity``) — else it is a guess elsewhere or a look-alike the RD found
    while the target was away, and the last box is reported again while the observer
    coasts. Everything else is followed as the RD alone would follow it, so a target
    that is still there under blur or fast motion is not given up. An extension of the
    paper."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.theta_bad > self.theta_good:
            raise ConfigError(f"theta_bad ({self.theta_bad:g}) must not exceed theta_good ({self.theta_good:g})")


SCHEDULES = ("speed", "economy", "budget")
CLOCKS = ("auto", "modelled", "measured")
NARROW_CHECKS = ("auto", "on", "off")


@dataclass(frozen=True)
class SwitchingParams(ParamGroup):
    """RD/FD switching module S (paper §3.1, Stage 2; Table 1)."""

    tau_low: float = bounded(0.40, low=0.0, high=1.0)
    """FD is suppressed (RD only) while ``Q_t < τ_low``..."""
    tau_high: float = bounded(0.65, low=0.0, high=1.0)
    """...until ``Q_t`` recovers above ``τ_high`` (hysteresis, so the switch does not
    oscillate at one threshold)."""
    f_target: float = bounded(30.0, low=0.0, high=10000.0, low_open=True)
    """Target tracking rate (FPS). Speed-aware interleaving runs one RD frame every
    ``N = ceil((t_RD − t_FD)/(τ − t_FD))`` frames, ``τ = 1/f_target``, whenever RD alone
    cannot meet ``τ``; RD every frame when it can. Higher: fewer RD frames, faster, less
    accurate. Table 1 gives 30–60."""
    rd_share: float = bounded(0.0, low=0.0, high=1.0)
    """Fixed-schedule mode for ablations: when > 0, RD runs on this share of frames, spread
    evenly (0.3 = RD on 30 % of frames), instead of the speed-aware schedule. The quality
    gate is off in this mode, so that the share holds: the gate's extra RD frames (where
    ``Q_t < τ_low``) would raise the share above the one asked for."""
    rd_budget: float = bounded(0.0, low=0.0, high=100.0)
    """The most RD calls per frame, every cause counted — the schedule, the gate, the FD's
    doubts, the drift guard, the search while LOST, recovery candidates, sweep tiles,
    hand-over proofs (:mod:`hclt_cli.loop.budget`) — granted by priority: a loss first,
    then the gate and the FD's doubts, then the schedule. The one number that trades
    accuracy for speed: lower is faster and, where a sequence needs more RD than it
    grants, less accurate there. 0 sets no budget of its own (``f_target`` still implies
    one); the ``budget`` schedule needs one."""
    rd_budget_window: int = bounded(300, low=1, high=100000)
    """Frames of budget the loop may save for a burst: a stretch the FD tracks alone saves
    calls (up to this many frames' worth), which a loss or a run of doubts later spends at
    up to the RD's full rate; a new track starts with them saved. Over any ``n`` frames
    the RD runs at most ``rd_budget · (n + rd_budget_window)`` times. Longer carries a
    hard stretch further at full RD rate; shorter keeps the RD calls closer to even."""
    max_fd_run: int = bounded(10, low=0, high=10000)
    """Longest run of FD frames between two RD frames, whatever the timing says: the FD is
    re-anchored by the RD at least this often, since it has no scale update."""
    fd_fallback_score: float = bounded(0.8, low=0.0, high=1.0)
    """The confidence the switch trusts a detection at. An FD detection whose confidence
    (:mod:`hclt_cli.detectors.confidence`: for KCF, the probability that it agrees with the
    RD, from its peak-to-sidelobe ratio) is below this is replaced, on the same frame, by an
    RD detection (an extension: the paper's gate acts on the smoothed ``Q_t``, which reacts a few frames late, while a
    weak correlation peak already says the FD is unsure). In the economy schedule an FD
    run also starts only after an RD detection at least this confident. Raises the RD
    share on hard frames only; 0 turns it off."""
    fd_takeover_score: float = bounded(0.0, low=0.0, high=1.0)
    """Budget schedule: the FD takes over from an RD detection only at least this
    confident; after a less confident one the RD runs again on the next frame (paid as a
    doubt), as the economy schedule does below ``fd_fallback_score``. Where an RD is
    often unsure on frames an occluder or a look-alike crosses, this keeps the FD from
    following what the RD was unsure of; where an RD is unsure of boxes that are right,
    it spends calls for nothing. 0: off."""
    time_ema: float = bounded(0.9, low=0.0, high=1.0, high_open=True)
    """EMA factor of the per-detector step times ``t_RD``, ``t_FD`` (paper leaves it open;
    0.9 follows a 10-frame window, enough to ride out a single slow frame)."""
    mode: str = "hybrid"
    """``hybrid``; ``rd-only`` or ``fd-only`` for ablations (the closed loop stays on)."""
    schedule: str = "economy"
    """How the hybrid spends the RD. ``budget``: within ``rd_budget``, the RD where a frame
    asks for it — the FD doubts its detection (``fd_fallback_score``), its box strays
    (the drift guard), the target is lost — and otherwise on a fixed share of the frames
    that re-anchors the FD (:data:`~hclt_cli.loop.switching.SCHEDULE_SHARE` of the
    budget, at least every ``max_fd_run + 1`` frames); no quality gate, since the doubts
    already call the RD on the frames the FD cannot follow. ``speed`` (the paper): the RD
    on every frame it can afford at ``f_target``, the FD only where the RD alone would be
    too slow.
    ``economy``: the FD wherever it can be trusted, the RD where it is needed — when the
    quality gate closes, when the FD doubts its own detection (``fd_fallback_score``),
    when its box strays (the drift guard), and at least every ``max_fd_run + 1``
    frames; in between, the FD runs for as many frames as it has lately agreed with the
    RD (:class:`~hclt_cli.loop.switching.Switch`). Costs a fraction of the RD's compute
    where the target is easy, the RD's own where it is not. The speed rule still bounds
    both: the RD never runs more often than ``f_target`` allows, except where the gate
    or a doubt asks for it."""
    narrow_checks: str = "auto"
    """Whether an FD's doubt (or a stray box) of a NORMAL frame is checked with the RD's
    narrower search (:attr:`~hclt_cli.detectors.base.ReliableDetector.narrow_region`,
    LightFC's fp32 graphs), centred where the FD searched: about 0.6 of a usual call.
    ``auto``: where a usual RD step takes longer than the frame interval ``1/f_target``
    and a narrower one does not (a camera faster than the RD: every usual call misses the
    next frame, the narrower one none, and the target moves little between two frames);
    ``on``: always; ``off``: never. Where the target moves farther between the frames
    taken (the shared sequences at every second frame) the narrower region missed
    targets that jumped out of it, and a chain of such misses lost them where the usual
    search kept them, so ``auto`` keeps the usual search where the RD keeps up, and where
    even the narrower call misses frames."""
    agree_iou: float = bounded(0.8, low=0.0, high=1.0, low_open=True)
    """Economy: on each RD frame the FD also searches (it costs little next to the RD), and
    it *agrees* when its box overlaps the RD's by at least this IoU. Each agreement lets
    the next FD run last one frame longer, each disagreement halves it. Higher trusts the
    FD less: shorter FD runs, more RD frames."""
    clock: str = "auto"
    """What the speed rule reads: ``measured`` step times (the wall clock), ``modelled``
    ones (fixed costs per detector call from the device profile's ``[costs]`` table or a
    calibration file, so that the schedule, and every box, is the same on a busy and an
    idle machine), or ``auto``: measured for live input, modelled for files, folders
    and evaluation (:mod:`hclt_cli.loop.clock`)."""
    fd_retrain_rate: float = bounded(1.0, low=0.0, high=1.0)
    """How the FD is re-trained from an RD result (paper: "RD-dependent template update";
    the rate is left open). 1.0 re-initialises the correlation filter at the RD box, so
    the FD never carries its own drift past an RD frame; lower values blend old and new."""
    fd_self_update_rate: float = bounded(0.0, low=0.0, high=1.0)
    """Interpolation rate of the FD's own update on FD frames. 0 keeps the FD template as
    the RD left it (no error propagation between RD frames); KCF's classic value is 0.02.
    In ``fd-only`` mode, where no RD refreshes it, 0 means the FD's own default rate."""

    def __post_init__(self) -> None:
        super().__post_init__()
        modes = ("hybrid", "rd-only", "fd-only")
        if self.mode not in modes:
            raise ConfigError(f"switching mode {self.mode!r} is not one of {', '.join(modes)}")
        if self.schedule not in SCHEDULES:
            raise ConfigError(f"schedule {self.schedule!r} is not one of {', '.join(SCHEDULES)}")
        if self.clock not in CLOCKS:
            raise ConfigError(f"clock {self.clock!r} is not one of {', '.join(CLOCKS)}")
        if self.narrow_checks not in NARROW_CHECKS:
            raise ConfigError(f"narrow_checks {self.narrow_checks!r} is not one of {', '.join(NARROW_CHECKS)}")
        if self.tau_low > self.tau_high:
            raise ConfigError(f"tau_low ({self.tau_low:g}) must not exceed tau_high ({self.tau_high:g})")
        if self.schedule == "budget" and self.rd_budget == 0 and self.mode == "hybrid" and self.rd_share == 0:
            raise ConfigError("the budget schedule needs rd_budget > 0 (RD calls per frame); for none, "
                              "set switching.schedule to economy or speed")


@dataclass(frozen=True)
class FeedforwardParams(ParamGroup):
    """Feature points (paper §3.3, feedforward; Table 1)."""

    use_feedforward: bool = True
    """FAST + LK feature points; off = ``r_f`` fixed at 1 and no FD correction (ablation)."""
    interval: int = bounded(3, low=1, high=10000)
    """The feature points run once this many frames have passed since they last ran, on
    RD and FD frames alike (the paper: "in practical applications, the feedforward
    regulation is typically applied every few frames"). They are then followed from the
    frame they last ran on, LK seeded with the motion predicted since; in between, the
    last retention terms hold, FD boxes are not corrected, and the ``r_f`` windows
    (``rf_window``, ``rf_lookback``) are shortened by the interval to span about as many
    frames as before. 1 runs them on every frame. LK is the largest part of the loop's
    own work, and the correction it gives FD boxes did not change the accuracy on the
    benchmark sequences (``docs/design-choices.md``)."""
    m_max: int = bounded(30, low=1, high=10000)
    """M_max, most feature points kept on the target (strongest FAST responses)."""
    m_min: int = bounded(5, low=1, high=10000)
    """M_min, fewest surviving points for the FD offset correction to apply."""
    lk_window: int = bounded(15, low=3, high=101)
    """w_LK, Lucas–Kanade window side (15×15)."""
    lk_levels: int = bounded(1, low=0, high=8)
    """Pyramid levels of LK; more follows faster motion at a little more cost."""
    eta: float = bounded(0.15, low=0.0, high=1.0)
    """η, weight of the point-cloud correction on FD detections:
    ``c = (1−η)·c_FD + η·c_flow``. Higher trusts the points more than the filter."""
    fast_threshold: int = bounded(12, low=1, high=255)
    """FAST intensity threshold. Lower finds more (weaker) corners on low-contrast targets."""
    fb_max_error: float = bounded(0.0, low=0.0)
    """Forward–backward LK check: a point whose backward track returns farther than this
    (px) does not survive. 0 turns the check off, which halves the LK cost; the median
    flow and the inside-the-box count already discard most bad tracks."""
    inner_margin: float = bounded(0.1, low=0.0, high=0.5, high_open=True)
    """Points are taken from the box shrunk by this share of its size per side, so that
    background corners at the edge do not count as target points."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.m_min > self.m_max:
            raise ConfigError(f"m_min ({self.m_min}) must not exceed m_max ({self.m_max})")


@dataclass(frozen=True)
class ObserverParams(ParamGroup):
    """Tracking State Observer: the 6-state Kalman filter (paper §3.2). The paper does
    not give Q and R; these are relative to the target diagonal ``d`` so one setting
    serves small and large targets."""

    use_feedback: bool = True
    """Feedback on: the KF prediction is the search centre and the drift-guard anchor.
    Off (ablation): the last box is."""
    accel_std: float = bounded(0.03, low=0.0)
    """Process noise: std of the target's acceleration per frame, × d. Higher follows
    sudden turns faster but smooths less."""
    scale_accel_std: float = bounded(0.01, low=0.0)
    """Process noise on the diagonal's rate of change, × d."""
    meas_std_rd: float = bounded(0.04, low=0.0, low_open=True)
    """Measurement noise of an RD box centre and diagonal, × d."""
    meas_std_fd: float = bounded(0.08, low=0.0, low_open=True)
    """Measurement noise of an FD box, × d: the FD is trusted less than the RD."""
    velocity_gain: float = bounded(0.0, low=0.0, high=1.0)
    """How far the search centre moves from the last box (shifted by the camera's motion
    when ``camera_motion`` is on) towards the observer's prediction: 1 searches at the
    predicted centre (the paper), 0 at the last box, as the RD alone does. 0 by default:
    a Siamese RD's window pulls each measurement towards the search centre, so the
    prediction fed the detector's own drift back into the next search and lost whole
    sequences the RD alone tracks (``docs/design-choices.md``)."""
    fd_velocity_gain: float = bounded(1.0, low=0.0, high=1.0)
    """The same for the FD's search: 1 (the default) searches the KCF at the predicted
    centre. The KCF finds a displacement only within a fraction of its padded crop (its
    response is cyclic and windowed), so a target that moves a large share of its size
    between frames leaves it, where the Siamese RDs' wider search regions still hold it at
    the last box; and the KCF's box is the measurement the observer trusts least, so its
    pull toward the search centre feeds less drift back than the RD's."""
    coast_velocity_decay: float = bounded(0.9, low=0.0, high=1.0)
    """While LOST the observer coasts (predict only); its velocity is multiplied by this
    each frame so a stale velocity does not carry the prediction off the image."""
    camera_motion: bool = False
    """Estimate camera motion from background LK flow and feed it as the control input
    ``u``. Off on datasets (the paper's ``u = 0``); live profiles turn it on."""
    camera_max_points: int = bounded(80, low=6, high=100000)
    """Background corners used for the camera-motion estimate."""
    output_filtered: bool = False
    """Report the observer's filtered centre and diagonal as the box instead of the
    detector's box (the paper's "temporal low-pass"; reduces jitter, may lag)."""


@dataclass(frozen=True)
class DriftGuardParams(ParamGroup):
    """Drift guard on FD detections (paper §3.1)."""

    gamma: float = bounded(3.0, low=0.0, low_open=True)
    """γ: an FD centre farther than γ target diagonals from the prediction is replaced by
    the prediction."""
    c_det_override: float = bounded(0.3, low=0.0, high=1.0)
    """``c_det`` reported for a guarded frame."""


@dataclass(frozen=True)
class RecoveryParams(ParamGroup):
    """The distracted search that re-finds a LOST target (paper §3.4.2)."""

    use_recovery: bool = True
    """Run the distracted search while LOST; off, the target is re-acquired only if the
    detector finds it again around the track."""
    alpha0: float = bounded(math.pi / 6, low=0.0, high=math.pi, low_open=True)
    """α₀, half-angle of the fan at loss (radians)."""
    r_alpha: float = bounded(math.pi / 30, low=0.0)
    """r_α, growth of the half-angle per frame since loss: ``α_k = α₀ + r_α·k``. Faster
    growth covers sudden turns sooner but spreads the search thinner."""
    rho0: float = bounded(2.0, low=0.0, low_open=True)
    """ρ₀, fan radius at loss in target diagonals: ``R_k = d·(ρ₀ + r_ρ·k)``."""
    r_rho: float = bounded(0.5, low=0.0)
    """r_ρ, growth of the radius per frame, in target diagonals."""
    whole_image_area: float = bounded(0.3, low=0.0, high=1.0, low_open=True)
    """The fan becomes the whole image when the target covers more than this share of
    it (a large target can reappear anywhere) or when ``α_k ≥ π``."""
    min_speed: float = bounded(0.5, low=0.0)
    """Below this speed at loss (px/frame) the direction is meaningless: the fan is a
    full disc around the predicted position."""
    m_rec: int = bounded(80, low=1, high=100000)
    """M_rec, most FAST points taken in the fan per buffered frame."""
    buffer_frames: int = bounded(30, low=1, high=10000)
    """Frames kept in the search buffer (their points, LK links and images)."""
    min_buffered: int = bounded(5, low=1, high=10000)
    """Frames to accumulate before candidates are evaluated (paper's M_min_acc)."""
    min_cluster_points: int = bounded(3, low=1, high=10000)
    """Clusters with fewer corners are not verified: isolated corners are texture."""
    accept_min: float = bounded(0.8, low=0.0, high=1.0)
    """A candidate must also reach this ``Q_cand`` (besides beating the best quality of
    the loss), so that weak distractors are not accepted early in a loss, when the best
    quality so far is still low (``Q_cand`` has no histogram or point factor, so it runs
    higher than the ``Q_inst`` it is compared with). At ``θ_p = 0.6``, 0.8 asks for an RD
    confidence of 0.48: a candidate about as likely right as wrong."""
    work_width: int = bounded(640, low=16, high=100000)
    """Frames are downscaled to at most this width for the search's corners and LK; the
    RD verifies candidates on the full frame."""
    worker: str = "thread"
    """``thread``: the search runs beside the loop and never delays a frame (live use).
    ``inline``: each frame's search work runs inside the loop step, so runs are exactly
    reproducible (``hclt eval``)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.min_buffered > self.buffer_frames:
            raise ConfigError(f"min_buffered ({self.min_buffered}) must not exceed "
                              f"buffer_frames ({self.buffer_frames})")
        if self.worker not in ("thread", "inline"):
            raise ConfigError(f"recovery worker {self.worker!r} is not thread or inline")


@dataclass(frozen=True)
class SweepParams(ParamGroup):
    """The global sweep (:mod:`hclt_cli.loop.sweep`): while the target is LOST, an extra
    RD search on LOST frames over tiles covering the image, which moves the track to a
    clearly better place. Not in the paper, whose distracted search looks only around
    where the target was lost: a target that comes back far from there is never looked
    for."""

    use_sweep: bool = True
    """Off, a target that left the search region is found again only by the distracted
    search, after LOST."""
    floor: float = bounded(0.5, low=0.0, high=1.0)
    """RD confidence (:mod:`hclt_cli.detectors.confidence`) a place must reach, in the
    wide tile search and again in the normal search around it: 0.5 is a place as likely
    the target as not. Lower re-finds more and accepts more distractors; the values
    around it scored close together (``docs/recovery-bench.md``)."""
    margin: float = bounded(0.1, low=0.0, high=1.0)
    """How much the tile's confidence must beat the current box's, so that the sweep does
    not trade a target for a distractor that scores about the same. A precaution: it
    changed little either way on the recovery bench (``docs/recovery-bench.md``)."""
    search_scale: float = bounded(1.5, low=1.0, high=3.0)
    """Tile side in the RD's own search regions (``4·sqrt(w·h)`` each): the widest the
    Siamese RDs still localise well at, so the fewest tiles cover the image."""
    footed_interval: int = bounded(2, low=1, high=1000)
    """LOST frames per tile while the loop's own search at the last box still has its
    footing (its box not shrunk onto the background): that search may still be following
    a target the RD is unsure of, and a tile on every frame halves the frames its calls
    last once the budget binds. Once the search has lost its footing, a tile on every
    LOST frame. 1: a tile on every LOST frame throughout."""


@dataclass(frozen=True)
class SamplerParams(ParamGroup):
    """Stage 1 on live input (paper §3.1): sample at
    ``f_S = min(f_C, f_T + Δf)`` and drop blurred frames. Files and folders bypass it
    (every frame is tracked) unless ``--realtime`` replays them at their native rate."""

    delta_f: float = bounded(2.0, low=0.0)
    """Δf, FPS above the tracking rate ``f_T`` at which frames are offered, so the queue
    never runs dry but does not overflow either. Higher keeps the tracker busier and
    the queue fuller (more late drops)."""
    rate_window: int = bounded(30, low=1, high=100000)
    """Inter-frame intervals in the moving average that estimates the camera rate f_C."""
    blur_ratio: float = bounded(1.2, low=1.0, low_open=True)
    """A sampled frame is dropped as blurred when its blur metric ``B_fft`` exceeds this
    many times the median ``B_fft`` of the stream's last ``blur_window`` kept frames: a
    stream's scene shifts ``B_fft`` more than blur does, so a frame is judged against its
    own stream (:class:`~hclt_cli.io.sampler.BlurGate`). Lower drops more, sharp frames
    too; higher lets milder blur through (``tests/test_blur.py`` measures both on the
    benchmark sequences; ``docs/design-choices.md``, Sampler). Must be above 1; 1.2 lies
    in the middle of the range that dropped the blurred copies there."""
    blur_window: int = bounded(9, low=1, high=100000)
    """Kept frames whose ``B_fft`` make the reference median. Shorter follows a changing
    scene sooner (fewer sharp frames dropped when the view turns to sky or water) but
    lets a few frames of unusual content move the median; longer is steadier but lags a
    drifting scene, and drops more sharp frames as it does. It also
    bounds how long a lasting change is resisted: after this many frames dropped by the
    ratio in a row, the stream is taken to have changed (a new view, refocusing) and
    those frames become the reference, so a short window would adopt a long burst of
    blur."""
    blur_warmup: int = bounded(5, low=1, high=100000)
    """Kept frames needed before the relative rule applies (a value above
    ``blur_window`` counts as ``blur_window``); until then only ``blur_threshold``
    drops frames. Fewer judges blur sooner after a stream starts, but on a median of
    fewer frames, which a blurred one among them moves more."""
    blur_threshold: float = bounded(1.0, low=0.0, high=1.0, low_open=True)
    """Absolute ceiling: a frame whose ``B_fft`` exceeds this is dropped whatever the
    stream's median (a covered lens, a camera that shows a flat frame). 1.0, the
    default, turns it off: sharp frames of one scene score above blurred ones of another
    (a view of sea and sky against a street), so no one value suits every camera; a
    deployment whose scene is known can set one. Lower drops more."""
    blur_size: int = bounded(320, low=8, high=100000)
    """Longest side of the gray frame the blur FFT runs on: the frame is reduced by
    powers of two until it fits, so 1280×720 and 640×360 become 320×180. Smaller is
    cheaper but blind to fine blur. Larger costs more (``benchmarks/blur_cost.py`` times
    it next to an HCLT step) and, as ``B_fft`` of sharp frames then nears
    1/``blur_ratio``, leaves the ratio less room, first in plain scenes."""
    blur_radius: float = bounded(0.2, low=0.0, high=1.0, low_open=True, high_open=True)
    """Radius of the low-frequency disc, as a fraction of the half-spectrum; energy
    outside it counts as detail. Larger counts only the finest detail and starts to miss
    mild blur; smaller counts coarse structure, which varies with the scene, as detail,
    and drops more sharp frames (``docs/design-choices.md``, Sampler)."""
    queue_size: int = bounded(2, low=1, high=10000)
    """Frames buffered between the sampler and the loop; the oldest is dropped (late)
    when full, so the loop always works on recent frames."""
    reconnect_attempts: int = bounded(3, low=0, high=100000)
    """Times a live source that stops delivering is reopened before the run ends."""
    reconnect_delay_s: float = bounded(1.0, low=0.0)
    """Wait between reconnection attempts, seconds."""


@dataclass(frozen=True)
class RuntimeParams(ParamGroup):
    """Where and how fast the detectors run; set by the device profile."""

    backend: str = "onnxruntime"
    """Inference backend of the RD: ``onnxruntime`` everywhere; ``rknn`` on an RK3588
    (needs ``rknn-toolkit-lite2`` and the ``.rknn`` files of ``hclt models export-rknn``);
    ``rknn-sim``: those ``.rknn`` builds in rknn-toolkit2's PC simulator, on any x86_64
    or aarch64 Linux with the toolkit's environment (``HCLT_RKNN_TOOLKIT``)."""
    npu_core_template: str = _NPU_CORES.template
    """NPU core of the template backbone on ``rknn``: ``0``, ``1``, ``2``, ``0_1``,
    ``0_1_2``, ``all`` or ``auto`` (the driver picks an idle core). It runs once per
    (re)initialisation, so sharing a core costs only that frame."""
    npu_core_search: str = _NPU_CORES.search
    """NPU core of the search backbone, which runs on every RD frame. A core of its own
    keeps it from queueing behind the other networks."""
    npu_core_head: str = _NPU_CORES.head
    """NPU core of the correlation head, which runs right after the search backbone."""
    rknn_int8_search: bool = False
    """Run the int8 search backbone (``export-rknn --int8``) instead of the fp16 one:
    the NPU's faster precision, at the price of features that agree less with the ONNX
    graph's, which can move the score's peak by a cell (``benchmarks/README.md`` scores
    both builds through the simulator)."""
    intra_op_threads: int = bounded(2, low=1, high=256)
    """onnxruntime intra-op threads of each RD session."""
    opencv_threads: int = bounded(1, low=0, high=256)
    """``cv2.setNumThreads``: 1 runs OpenCV's functions on the calling thread, as 0 does
    (OpenCV's meaning of 0: no threading, not "choose"); N > 1 on a pool of N."""
    target_threads: int = bounded(0, low=0, high=256)
    """Threads that step the targets of a multi-target run at once where the RD budget's
    credit lets no order change a grant (on the modelled clock with the search inline the
    records are the same either way); 0: one per ``intra_op_threads`` cores the machine
    has, 1: one target after the other. Where more than one, each of the group's RD calls
    may use the cores of all of them (``TrackerBuilder.group_runtime``)."""
    rd: str = "nanotrack-v3"
    """The Reliable Detector."""
    fd: str = "kcf"
    """The Fast Detector."""
    input_scale: float = bounded(1.0, low=0.0, high=4.0, low_open=True)
    """Frames are resized by this factor before tracking (boxes are reported in the
    original frame); 0.5 quarters the pixel work on 1080p input."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.backend not in BACKENDS:
            raise ConfigError(f"backend {self.backend!r} is not one of {', '.join(BACKENDS)}")
        for role in ("template", "search", "head"):
            core = getattr(self, f"npu_core_{role}")
            if core not in NPU_CORES:
                raise ConfigError(
                    f"npu_core_{role} {core!r} is not one of {', '.join(NPU_CORES)}"
                )

    def config(self) -> RuntimeConfig:
        """The budget this ``[runtime]`` table asks for, as the sessions take it."""
        return RuntimeConfig(
            backend=self.backend,
            intra_op_threads=self.intra_op_threads,
            opencv_threads=self.opencv_threads,
            npu_cores=NpuCores(template=self.npu_core_template, search=self.npu_core_search,
                               head=self.npu_core_head),
            rknn_int8_search=self.rknn_int8_search,
        )


@dataclass(frozen=True)
class HCLTParams:
    """All of HCLT's parameters, grouped by the component they belong to."""

    quality: QualityParams = field(default_factory=QualityParams)
    hysteresis: HysteresisParams = field(default_factory=HysteresisParams)
    switching: SwitchingParams = field(default_factory=SwitchingParams)
    feedforward: FeedforwardParams = field(default_factory=FeedforwardParams)
    observer: ObserverParams = field(default_factory=ObserverParams)
    drift_guard: DriftGuardParams = field(default_factory=DriftGuardParams)
    recovery: RecoveryParams = field(default_factory=RecoveryParams)
    sweep: SweepParams = field(default_factory=SweepParams)
    sampler: SamplerParams = field(default_factory=SamplerParams)
    runtime: RuntimeParams = field(default_factory=RuntimeParams)

    def __post_init__(self) -> None:
        check_types(self)

    def as_dict(self) -> dict[str, dict[str, Any]]:
        """Nested plain dict (group → name → value), as recorded in every output."""
        return dataclasses.asdict(self)

    def with_values(self, values: dict[str, Any]) -> HCLTParams:
        """A copy with ``{name or group.name: value}`` applied (values already typed or
        strings to be parsed); raises ConfigError on unknown names or bad values."""
        changes: dict[str, dict[str, Any]] = {}
        for key, raw in values.items():
            group_name, name = _locate(key)
            changes.setdefault(group_name, {})[name] = _coerce(getattr(self, group_name), name, raw)
        # each group is rebuilt once, with all its changes: its cross-checks (tau_low ≤
        # tau_high...) see the new values together, whatever order they were given in
        return replace(self, **{g: replace(getattr(self, g), **c) for g, c in changes.items()})


def _groups() -> dict[str, type]:
    return {f.name: f.default_factory for f in fields(HCLTParams)}  # type: ignore[misc]


def qualified_name(key: str) -> str:
    """``group.name`` for a parameter given as ``name`` or ``group.name``; ConfigError if
    unknown or ambiguous."""
    return ".".join(_locate(key))


ParamsLike = HCLTParams | ParamGroup | Mapping[str, Any]
"""Parameters as the library takes them: a whole :class:`HCLTParams`, one group of it (a
:class:`SwitchingParams`...), or a mapping of ``name`` or ``group.name`` to a value."""


def param_values(params: ParamsLike | Sequence[ParamsLike] | None) -> dict[str, Any]:
    """``params`` (one part or a list of them, later parts over earlier) as
    ``{group.name: value}``, to apply over a device profile with
    :meth:`HCLTParams.with_values`.

    An object is taken whole, as it was made and checked: an :class:`HCLTParams` sets every
    value, a group every value of its group, so that what runs is what the caller built
    and no profile value slips in beside it. A mapping sets only the values it names, over
    whatever it is applied to; its values may be typed or text, as on the command line.
    Anything else is a :class:`ConfigError`."""
    if params is None:
        return {}
    parts = params if isinstance(params, Sequence) and not isinstance(params, str) else [params]
    values: dict[str, Any] = {}
    for part in parts:
        if isinstance(part, HCLTParams):
            for group in fields(part):
                values.update(_group_values(getattr(part, group.name)))
        elif isinstance(part, ParamGroup):
            values.update(_group_values(part))
        elif isinstance(part, Mapping):
            for key, value in part.items():
                if not isinstance(key, str):
                    raise ConfigError(f"a parameter name is text such as 'quality.beta', got {key!r}")
                values[qualified_name(key)] = value
        else:
            raise ConfigError(f"params take HCLTParams, a parameter group such as SwitchingParams, a mapping of "
                              f"name to value, or a list of these; got {type(part).__name__}")
    return values


def _group_values(group: ParamGroup) -> dict[str, Any]:
    """Every value of ``group`` as ``{group.name: value}``."""
    owner = next(name for name, cls in _groups().items() if isinstance(group, cls))
    return {f"{owner}.{f.name}": getattr(group, f.name) for f in fields(group)}


def _locate(key: str) -> tuple[str, str]:
    """Find the group of a parameter named ``name`` or ``group.name``."""
    groups = _groups()
    if "." in key:
        group, name = key.split(".", 1)
        if group in groups and name in {f.name for f in fields(groups[group])}:
            return group, name
    else:
        owners = [g for g, cls in groups.items() if key in {f.name for f in fields(cls)}]
        if len(owners) == 1:
            return owners[0], key
        if len(owners) > 1:
            raise ConfigError(f"parameter {key!r} is ambiguous; write one of {', '.join(f'{g}.{key}' for g in owners)}")
    raise ConfigError(f"unknown parameter {key!r}; `hclt params` lists them")


def _coerce(group: Any, name: str, raw: Any) -> Any:
    """Turn ``raw`` (a TOML value or a command-line string) into the field's type."""
    hint = typing.get_type_hints(type(group))[name]
    try:
        if isinstance(raw, bool) and hint is not bool:  # TOML's true is not a number of threads
            raise ValueError(raw)
        if hint is bool:
            if isinstance(raw, bool):
                return raw
            text = str(raw).strip().lower()
            if text in {"1", "true", "yes", "on"}:
                return True
            if text in {"0", "false", "no", "off"}:
                return False
            raise ValueError(raw)
        if hint is int:
            value = int(raw) if not isinstance(raw, float) or raw.is_integer() else None
            if value is None:
                raise ValueError(raw)
            return value
        if hint is float:
            number = float(raw)
            if not math.isfinite(number):
                raise ValueError(raw)
            return number
        if hint is str:
            return str(raw)
        if typing.get_origin(hint) is tuple:
            items = raw if isinstance(raw, (list, tuple)) else str(raw).strip("()[] ").split(",")
            if any(isinstance(v, bool) or (isinstance(v, float) and not v.is_integer()) for v in items):
                raise ValueError(raw)
            return tuple(int(v) for v in items)
    except (TypeError, ValueError):
        pass
    else:
        raise AssertionError(f"unhandled parameter type {hint} for {name}")
    raise ConfigError(f"bad value {raw!r} for parameter {name!r} (expected {_type_name(hint)})")


def _type_name(hint: Any) -> str:
    if isinstance(hint, type):
        return hint.__name__
    if isinstance(hint, types.GenericAlias):
        return str(hint)
    return repr(hint)


def search_inline(overrides: Mapping[str, Any], given: Iterable[str] = ()) -> dict[str, Any]:
    """``overrides`` with the distracted search inline (``recovery.worker=inline``) unless
    they, or the names in ``given`` (what a profile or the user already set), set its
    worker: what a run whose boxes must not depend on the machine's load needs (an
    evaluation, a file, a VOT or got10k session), since on its worker thread a search's
    RD calls land in whichever frame it finishes in."""
    if {"worker", "recovery.worker"} & {*overrides, *given}:
        return dict(overrides)
    return {**overrides, "recovery.worker": "inline"}


MAX_FRAME_RATE = 1000.0
"""The highest source rate taken as a camera's: a stream that reports more (or none) says
nothing about how fast its frames come."""


def at_frame_rate(overrides: Mapping[str, Any], fps: float | None, given: Iterable[str] = ()) -> dict[str, Any]:
    """``overrides`` with the hybrid's target rate (``switching.f_target``) set to ``fps``,
    the rate the frames arrive at, unless they or the names in ``given`` (what the user
    set) set it, or the rate is unknown. A camera's rate is the rate the tracker must keep
    up with: it decides, among other things, whether a usual RD call misses the next
    frame (``switching.narrow_checks``)."""
    known = fps is not None and math.isfinite(fps) and 0.0 < fps <= MAX_FRAME_RATE
    if not known or {"f_target", "switching.f_target"} & {*overrides, *given}:
        return dict(overrides)
    return {**overrides, "switching.f_target": f"{fps:g}"}


def parse_assignments(items: tuple[str, ...] | list[str]) -> dict[str, str]:
    """``["beta=0.7", "f_target=60"]`` → ``{"beta": "0.7", "f_target": "60"}``."""
    out: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ConfigError(f"--param expects name=value, got {item!r}")
        out[name.strip()] = value.strip()
    return out


# -- device profiles -------------------------------------------------------------------


def builtin_profiles() -> dict[str, Path]:
    """Profiles shipped with hclt: ``name → path`` of ``hclt_cli/profiles/*.toml``."""
    folder = resources.files("hclt_cli") / "profiles"
    return {Path(str(p)).stem: Path(str(p)) for p in folder.iterdir() if str(p).endswith(".toml")}


DECODE_COST = "decode_per_megapixel"
"""The ``[costs]`` entry for decoding an input frame, in ms per megapixel."""


@dataclass(frozen=True)
class Profile:
    """A device profile: a name, where it came from, the overrides it applies, and what
    each detector call costs on that device (``[costs]``: detector name → milliseconds
    per call, ``loop`` → milliseconds per step for the loop's own work), which the
    modelled scheduling clock charges (:mod:`hclt_cli.loop.clock`), and
    ``decode_per_megapixel`` → milliseconds per megapixel of input decoded, which
    ``hclt eval --realtime`` charges."""

    name: str
    path: Path | None
    description: str
    overrides: dict[str, Any]
    costs: dict[str, float] = field(default_factory=dict)
    per_rd: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Values for one RD only (``[rd.<name>.<group>]`` tables): where that RD's own
    measurements put its best value elsewhere than the profile's (the RD budget of an RD
    whose calls cost little next to the loop's own work, say)."""

    def params(self, values: Mapping[str, Any] | None = None, base: HCLTParams | None = None) -> HCLTParams:
        """The profile's values over ``base`` (default: the built-in defaults), then
        ``values`` over them. The RD the result runs — the profile's, or one ``values``
        choose — brings its own ``[rd.<name>]`` values in between, so a caller's value
        always wins and choosing an RD brings the profile's values for it."""
        own = (base or HCLTParams()).with_values(self.overrides)
        given = dict(values or {})
        chosen = own.with_values(given)
        for_rd = self.per_rd.get(chosen.runtime.rd)
        return own.with_values({**for_rd, **given}) if for_rd else chosen


def load_profile(name_or_path: str) -> Profile:
    """A built-in profile by name (``pc``, ``rk3588``) or a user's TOML file by path.

    A profile file has an optional top-level ``description``, one table per parameter
    group (``[quality]``, ``[switching]``...) holding the values it overrides, and an
    optional ``[costs]`` table (see :class:`Profile`).
    """
    if isinstance(name_or_path, Path):
        name_or_path = str(name_or_path)
    if not isinstance(name_or_path, str) or not name_or_path:
        raise ConfigError(f"a device profile is a name (pc, rk3588) or a .toml path, got {name_or_path!r}")
    known = builtin_profiles()
    path = known.get(name_or_path) or Path(name_or_path)
    if not path.is_file():
        if name_or_path.endswith(".toml") or "/" in name_or_path:
            raise ConfigError(f"profile file {name_or_path} does not exist")
        raise ConfigError(f"unknown profile {name_or_path!r}; built-in: {', '.join(sorted(known))}, "
                          "or give a .toml path")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise ConfigError(f"cannot read profile {path}: it is not UTF-8 text") from None
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise ConfigError(f"cannot read profile {path}: {err}") from None
    description = data.pop("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"profile {path.name}: description must be text, got {description!r}")
    costs = _costs(path, data.pop("costs", {}))
    per_rd = _per_rd(path, data.pop("rd", {}))
    groups = _groups()
    overrides: dict[str, Any] = {}
    for group, values in data.items():
        if group not in groups:
            raise ConfigError(f"profile {path.name}: unknown section [{group}]; sections: {', '.join(groups)}")
        if not isinstance(values, dict):
            raise ConfigError(f"profile {path.name}: {group} must be a table [{group}] of name = value, "
                              f"got {group} = {values!r}")
        for name, value in values.items():
            overrides[f"{group}.{name}"] = value
    profile = Profile(path.stem if path not in known.values() else name_or_path, path, description, overrides, costs,
                      per_rd)
    profile.params()  # validate names and values now, with the profile named in the error
    for rd in per_rd:
        profile.params({"runtime.rd": rd})
    return profile


def _per_rd(path: Path, table: Any) -> dict[str, dict[str, Any]]:
    """The ``[rd.<name>.<group>]`` tables of a profile: ``{rd: {group.name: value}}``."""
    from hclt_cli.detectors.base import detector_specs

    rds = [name for name, spec in detector_specs().items() if spec.kind == "rd"]
    groups = _groups()
    if not isinstance(table, dict):
        raise ConfigError(f"profile {path.name}: rd must be tables [rd.<name>.<group>] of name = value")
    per_rd: dict[str, dict[str, Any]] = {}
    for rd, sections in table.items():
        if rd not in rds:
            raise ConfigError(f"profile {path.name}: [rd.{rd}]: not a reliable detector; known: {', '.join(rds)}")
        if not isinstance(sections, dict) or not all(isinstance(v, dict) for v in sections.values()):
            raise ConfigError(f"profile {path.name}: [rd.{rd}] must hold tables [rd.{rd}.<group>] of name = value")
        values: dict[str, Any] = {}
        for group, entries in sections.items():
            if group not in groups or group == "runtime":
                raise ConfigError(f"profile {path.name}: [rd.{rd}.{group}]: not a parameter group an RD may set; "
                                  f"groups: {', '.join(g for g in groups if g != 'runtime')}")
            values.update({f"{group}.{name}": value for name, value in entries.items()})
        per_rd[str(rd)] = values
    return per_rd


NARROW_SUFFIX = "-narrow"
"""``<rd>-narrow`` in a ``[costs]`` table: the RD's call over its narrower region
(:attr:`~hclt_cli.detectors.base.ReliableDetector.narrow_region`)."""


def _costs(path: Path, table: Any) -> dict[str, float]:
    """The ``[costs]`` table of a profile: positive finite milliseconds by name."""
    if not isinstance(table, dict):
        raise ConfigError(f"profile {path.name}: [costs] must be a table of detector = milliseconds")
    from hclt_cli.detectors.base import detector_specs

    specs = detector_specs()
    known = [*specs, *(name + NARROW_SUFFIX for name, spec in specs.items() if spec.kind == "rd"), "loop", DECODE_COST]
    costs = {}
    for name, value in table.items():
        if name not in known:
            raise ConfigError(f"profile {path.name}: [costs] {name}: not a detector, loop nor {DECODE_COST}; known: "
                              f"{', '.join(known)}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ConfigError(f"profile {path.name}: [costs] {name} = {value!r} is not a time in milliseconds")
        costs[str(name)] = float(value)
    return costs


def describe() -> list[tuple[str, str, Any, str, str]]:
    """(group, name, default, range, doc) for every parameter: what ``hclt params``
    prints."""
    import ast
    import inspect

    rows = []
    for group, cls in _groups().items():
        docs = _field_docs(cls, ast, inspect)
        for f in fields(cls):
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc, operator]
            rows.append((group, f.name, default, range_text(f), docs.get(f.name, "")))
    return rows


def _field_docs(cls: type, ast: Any, inspect: Any) -> dict[str, str]:
    """Attribute docstrings (the string literal after each field) of a dataclass."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body
    docs = {}
    for node, nxt in itertools.pairwise(body):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant):
            docs[node.target.id] = " ".join(str(nxt.value.value).split())
    return docs
