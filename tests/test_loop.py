"""The closed loop's mechanics with scripted detectors: drift guard, feedforward
correction, FD re-training from RD, LOST and coasting, the record."""

import math

import numpy as np
import pytest

from hclt_cli.detectors.base import Detection
from hclt_cli.errors import ConfigError
from hclt_cli.geometry import Box
from hclt_cli.loop.budget import RDBudget
from hclt_cli.loop.clock import ModelledClock
from hclt_cli.loop.record import COLUMNS, FrameRecord
from hclt_cli.loop.tracker import HCLTracker
from hclt_cli.params import HCLTParams


class Scripted:
    """A detector whose answers the test dictates: a box offset from the search centre,
    wherever it is pointed and however wide it searches."""

    narrow_region = None

    def __init__(self, name, offset=(0.0, 0.0), score=1.0):
        self.name, self.offset, self.score = name, offset, score
        self.updates: list[tuple[Box, float | None]] = []
        self.size = None
        self.elapsed: list[int] = []

    def init(self, frame, box):
        self.size = box.size

    def detect(self, frame, center, size, *, search_scale=1.0, elapsed=1):
        self.elapsed.append(elapsed)
        w, h = self.size or size
        return Detection(
            Box.from_center(center[0] + self.offset[0], center[1] + self.offset[1], w, h),
            self.score,
            self.score,
        )

    def update(self, frame, box, rate=None):
        self.updates.append((box, rate))
        self.size = box.size

    def footprint(self, box):
        return Box(0.0, 0.0, 1e6, 1e6)  # the whole frame: the updates' boxes stay in frame pixels


def _frame(seed=0):
    rng = np.random.default_rng(seed)
    return (rng.random((240, 320, 3)) * 255).astype(np.uint8)


def _tracker(rd, fd, **values):
    return HCLTracker(rd, fd, HCLTParams().with_values(values))


def test_drift_guard_anchors_fd_to_prediction():
    rd, fd = Scripted("rd"), Scripted("fd", offset=(200.0, 0.0), score=0.9)
    t = _tracker(rd, fd, mode="fd-only", use_feedforward="off")
    t.init(_frame(), Box(100, 100, 20, 20))  # d ≈ 28.3; γ·d ≈ 85 < 200
    rec = t.step(_frame())
    assert rec.drift_guard and rec.score == pytest.approx(0.3)
    assert (rec.x + rec.w / 2, rec.y + rec.h / 2) == pytest.approx((rec.pred_cx, rec.pred_cy))


def test_drift_guard_leaves_small_fd_motion_alone():
    rd, fd = Scripted("rd"), Scripted("fd", offset=(10.0, 0.0), score=0.9)
    t = _tracker(rd, fd, mode="fd-only", use_feedforward="off")
    t.init(_frame(), Box(100, 100, 20, 20))
    rec = t.step(_frame())
    assert not rec.drift_guard and rec.score == 0.9
    assert rec.x == pytest.approx(110.0)


def test_rd_frames_retrain_fd_with_the_rd_box():
    rd, fd = Scripted("rd", offset=(3.0, 0.0)), Scripted("fd")
    t = _tracker(rd, fd, mode="rd-only", fd_retrain_rate=0.5, use_feedforward="off")
    t.init(_frame(), Box(100, 100, 20, 20))
    rec = t.step(_frame())
    assert rec.detector == "RD"
    box, rate = fd.updates[-1]
    assert rate == 0.5 and box.x == pytest.approx(rec.x)


def test_feedforward_corrects_fd_towards_point_flow():
    """A static textured frame: the points do not move, so the flow centre is the old
    centre and an FD that claims a 10 px move is pulled back by η."""
    frame = _frame(1)
    rd, fd = Scripted("rd"), Scripted("fd", offset=(10.0, 0.0))
    t = _tracker(rd, fd, mode="fd-only", eta=0.2, use_feedback="off", interval="1")
    t.init(frame, Box(100, 80, 60, 60))
    rec = t.step(frame)
    assert rec.feedforward
    assert rec.ff_dx == pytest.approx(-0.2 * 10.0, abs=0.2)
    assert rec.points_tracked >= 5


class Aimed(Scripted):
    """A scripted detector that also notes where it was asked to search."""

    def __init__(self, name, offset=(0.0, 0.0), score=1.0):
        super().__init__(name, offset, score)
        self.centers: list[tuple[float, float]] = []

    def detect(self, frame, center, size, *, search_scale=1.0, elapsed=1):
        self.centers.append(center)
        return super().detect(frame, center, size, search_scale=search_scale, elapsed=elapsed)


@pytest.mark.parametrize("gain", [1.0, 0.0])
def test_the_fd_searches_fd_velocity_gain_of_the_way_to_the_prediction(gain):
    """A target the FD finds 6 px right of wherever it looks: the observer learns the
    motion, and the FD's next search starts at its prediction (1) or the last box (0)."""
    fd = Aimed("fd", offset=(6.0, 0.0), score=0.95)
    t = _tracker(Scripted("rd"), fd, mode="fd-only", use_feedforward="off", fd_velocity_gain=gain)
    t.init(_frame(), Box(100, 100, 20, 20))
    for _ in range(6):
        last = t.box
        rec = t.step(_frame())
    searched = fd.centers[-1]
    assert rec.pred_cx > last.cx + 3.0  # the observer has learnt the motion
    expected = (rec.pred_cx, rec.pred_cy) if gain else last.center
    assert searched == pytest.approx(expected)
    assert (rec.fd_search_cx, rec.fd_search_cy) == pytest.approx(searched)  # the record says where
    assert (rec.search_cx, rec.search_cy) == pytest.approx(last.center)  # the RD's search: the last box


class Doubting(Aimed):
    """An FD that finds the target 6 px right of wherever it looks, sure of it but on
    frame ``doubt``."""

    def __init__(self, doubt):
        super().__init__("fd", offset=(6.0, 0.0), score=0.95)
        self.doubt, self.calls = doubt, 0

    def detect(self, frame, center, size, *, search_scale=1.0, elapsed=1):
        self.calls += 1
        self.score = 0.3 if self.calls == self.doubt else 0.95
        return super().detect(frame, center, size, search_scale=search_scale, elapsed=elapsed)


class Narrowing(Aimed):
    """An RD with a narrow search, which notes the regions it was asked for."""

    def __init__(self, narrow_region):
        super().__init__("rd")
        self.narrow_region = narrow_region
        self.scales: list[float] = []

    def detect(self, frame, center, size, *, search_scale=1.0, elapsed=1):
        self.scales.append(search_scale)
        return super().detect(frame, center, size, search_scale=search_scale, elapsed=elapsed)


@pytest.mark.parametrize(("region", "checks", "rd_ms", "narrow"), [
    (0.75, "on", 10.0, True),
    (0.75, "off", 50.0, False),
    (0.75, "auto", 50.0, True),  # a usual RD step (50.5 ms) misses the next frame at 30 FPS
    (0.75, "auto", 10.0, False),  # one (10.5 ms) that keeps up
    (None, "on", 50.0, False),
])
def test_a_doubt_is_checked_by_the_rds_narrow_search_where_the_fd_searched(region, checks, rd_ms, narrow):
    """The FD doubts itself on its fifth call: where ``narrow_checks`` asks for it (``on``,
    or ``auto`` with a usual RD step longer than the frame interval), an RD with a narrow
    search checks it there, centred where the FD searched, and the record counts the call
    as narrow; an RD without one, or with the checks off or not needed, searches its usual
    region at the last box."""
    rd, fd = Narrowing(region), Doubting(doubt=5)
    params = HCLTParams().with_values({"use_feedforward": "off", "schedule": "budget", "rd_budget": 1.0,
                                       "narrow_checks": checks, "f_target": 30.0})
    t = HCLTracker(rd, fd, params, clock=ModelledClock(rd_ms=rd_ms, fd_ms=1.0, loop_ms=0.5))
    t.init(_frame(), Box(100, 100, 20, 20))
    fd.calls = 0  # the start-up's timing calls do not count
    for _ in range(12):
        last = t.box
        rec = t.step(_frame())
        if rec.switch_reason == "fallback":
            break
    assert rec.switch_reason == "fallback" and rec.detector == "RD"
    assert rec.pred_cx > last.cx + 1.0  # the observer has learnt the motion: the FD searched ahead
    assert rd.scales[-1] == (region if narrow else 1.0)
    where = fd.centers[-1] if narrow else last.center
    assert rd.centers[-1] == pytest.approx(where)
    assert rec.rd_narrow == int(narrow) and rec.rd_doubt == 1


def test_sustained_bad_quality_enters_lost_and_coasts():
    rd, fd = Scripted("rd", score=0.05), Scripted("fd", score=0.05)
    t = _tracker(rd, fd, warmup_frames=0, n_bad=3, use_feedforward="off")
    t.init(_frame(), Box(100, 100, 20, 20))
    states = [t.step(_frame()).state for _ in range(5)]
    assert states[:2] == ["NORMAL", "NORMAL"] and states[2:] == ["LOST"] * 3
    rec = t.step(_frame())
    assert rec.detector == "RD" and rec.switch_reason == "gate"
    assert rec.confidence == 0.0


def _lost(rd, fd, **values):
    t = _tracker(rd, fd, warmup_frames=0, n_bad=2, m_good=2, use_feedforward="off", **values)
    t.init(_frame(), Box(100, 100, 20, 20))
    for _ in range(3):
        t.step(_frame())
    assert t.hysteresis.state.value == "LOST"
    return t


class Shrinking(Scripted):
    """An RD that, unsure, gives a box a quarter smaller on every call: a search that
    shrinks onto the background while the target is away."""

    def detect(self, frame, center, size, *, search_scale=1.0, elapsed=1):
        w, h = size
        return Detection(Box.from_center(*center, 0.75 * w, 0.75 * h), self.score, self.score)


class SharingSpy(RDBudget):
    """A budget that remembers what the loop said of its searches on each frame."""

    def __init__(self, *args):
        super().__init__(*args)
        self.said: list[bool] = []

    def share_searches(self, on):
        self.said.append(on)
        super().share_searches(on)


def test_the_searches_share_the_calls_once_the_loops_own_search_has_shrunk_to_half_the_target():
    """While LOST the loop's own search follows its RD's boxes; once they have shrunk below
    half the target's diagonal at the loss, the searches share the calls, and not before
    (nor while the target is tracked)."""
    rd, fd = Shrinking("rd", score=0.05), Scripted("fd", score=0.05)
    params = HCLTParams().with_values({"warmup_frames": 0, "n_bad": 2, "use_feedforward": "off", "mode": "rd-only"})
    budget = SharingSpy(None, params.switching.rd_budget_window)
    t = HCLTracker(rd, fd, params, budget=budget)
    t.init(_frame(), Box(100, 100, 40, 40))
    records = [t.step(_frame()) for _ in range(8)]
    loss_diag = t.reacquire.loss.box.diag
    for before, said in zip(records, budget.said[1:], strict=False):  # said at the start of the next step
        assert said == (before.state == "LOST" and math.hypot(before.w, before.h) < 0.5 * loss_diag)
    assert budget.said[0] is False and any(budget.said) and not all(budget.said)


def test_a_proven_rd_detection_ends_the_loss_on_its_frame():
    rd, fd = Scripted("rd", score=0.05), Scripted("fd", score=0.05)
    t = _lost(rd, fd)
    rd.score = 0.6  # c_term = clip(0.6/θ_p) = 1 ≥ accept_min
    rec = t.step(_frame())
    assert rec.state == "NORMAL" and rec.recovered and rec.detector == "RD"
    assert fd.updates[-1][1] == 1.0  # FD re-initialised where tracking resumed


def test_recovers_to_normal_after_good_frames():
    """An RD detection good enough for the hysteresis but short of the proof
    (``accept_min``) ends the loss after ``M_good`` frames, not at once."""
    rd, fd = Scripted("rd", score=0.05), Scripted("fd", score=0.05)
    t = _lost(rd, fd, accept_min=1.0)
    rd.score = 0.55  # c_term ≈ 0.92: good, not proof
    records = [t.step(_frame()) for _ in range(2)]
    assert [r.state for r in records] == ["LOST", "NORMAL"]
    assert fd.updates[-1][1] == 1.0  # FD re-initialised where tracking resumed
    # Q_t restarts from the quality that ended the loss, not from the loss's low EMA
    assert records[-1].q_t < records[-1].q_inst - 0.05  # the frame's EMA still lags ...
    assert t.quality.q_t == pytest.approx(records[-1].q_inst)  # ... the next starts from Q_inst


def test_record_columns_and_scaling():
    assert COLUMNS[0] == "frame" and "q_t" in COLUMNS and "t_step_ms" in COLUMNS
    rec = FrameRecord(3, x=10.0, y=20.0, w=30.0, h=40.0, q_t=0.5, search_cx=5.0)
    half = rec.scaled(0.5)
    assert (half.x, half.w, half.search_cx, half.q_t, half.frame) == (5.0, 15.0, 2.5, 0.5, 3)


def test_input_scale_reports_input_coordinates():
    rd, fd = Scripted("rd", offset=(4.0, 0.0)), Scripted("fd")
    t = _tracker(rd, fd, mode="rd-only", input_scale=0.5, use_feedforward="off")
    init = t.init(_frame(), Box(100, 100, 40, 40))
    assert (init.x, init.w) == pytest.approx((100.0, 40.0))
    rec = t.step(_frame())
    # the detector moved 4 px in the half-size working frame = 8 px in the input frame
    assert rec.x == pytest.approx(108.0, abs=0.5) and rec.w == pytest.approx(40.0)
    assert not math.isnan(rec.q_t)


def test_fd_reinitialisation_is_deferred_to_the_fd_frame_that_needs_it():
    """With fd_retrain_rate 1, only the last RD box before an FD frame matters: the FD is
    re-initialised there, once, just before it runs — and never while the RD runs alone."""
    rd, fd = Scripted("rd", offset=(2.0, 0.0)), Scripted("fd")
    t = _tracker(rd, fd, mode="rd-only", use_feedforward="off")
    t.init(_frame(), Box(100, 100, 20, 20))
    for _ in range(5):
        t.step(_frame())
    assert fd.updates == []  # RD on every frame: no FD training at all
    t.params = t.params.with_values({"mode": "hybrid", "rd_share": "0.5"})
    t.switch.params = t.params.switching
    records = [t.step(_frame()) for _ in range(4)]
    detectors = [r.detector for r in records]
    assert detectors == ["FD", "RD", "FD", "RD"]
    assert [rate for _, rate in fd.updates] == [1.0, 1.0]
    # each training used the RD box of the frame just before the FD frame
    assert fd.updates[1][0].x == pytest.approx(records[1].x)


def test_feedforward_interval_runs_the_points_every_few_frames_whatever_the_detector():
    """feedforward.interval = 3: the points run every third frame only, on RD and FD
    frames alike, their retention terms held in between; FD boxes are corrected only on
    the frames they ran."""
    frame = _frame(1)
    for mode in ("rd-only", "fd-only"):
        rd, fd = Scripted("rd"), Scripted("fd", offset=(4.0, 0.0))
        t = _tracker(rd, fd, mode=mode, interval="3")
        t.init(frame, Box(100, 100, 40, 40))
        records = [t.step(frame) for _ in range(7)]
        ran = [r.points_tracked > 0 for r in records]
        assert ran == [False, False, True, False, False, True, False], mode  # frames 3 and 6
        assert all(r.r_f == records[2].r_f for r in records[2:5])  # held until frame 6
        assert [r.feedforward for r in records] == (ran if mode == "fd-only" else [False] * 7)


def test_feedforward_interval_must_be_a_positive_frame_count():
    with pytest.raises(ConfigError):
        HCLTParams().with_values({"feedforward.interval": "0"})


def _two_colour_frame():
    """Grey everywhere, a red square at (100..140, 100..140): the target's colours."""
    frame = np.full((240, 320, 3), 128, np.uint8)
    frame[100:140, 100:140] = (0, 0, 255)
    return frame


def test_after_a_bad_frame_a_jump_to_a_place_that_does_not_look_like_the_target_is_not_followed():
    frame = _two_colour_frame()
    rd, fd = Scripted("rd"), Scripted("fd")
    t = _tracker(rd, fd, mode="rd-only", use_feedforward="off", use_recovery="off", use_sweep="off")
    t.init(frame, Box(100, 100, 40, 40))
    for _ in range(3):
        t.step(frame)  # confident frames: the appearance reference is the red square
    rd.score = 0.01
    bad = t.step(frame)
    assert bad.q_inst < 0.3 and not bad.held  # no jump: followed, as the RD alone would
    rd.score, rd.offset = 1.0, (120.0, 60.0)  # a confident detection on grey, far away
    jump = t.step(frame)
    assert jump.held and jump.hold == "jump" and jump.box.center == pytest.approx((120.0, 120.0))
    rd.offset = (0.0, 0.0)
    back = t.step(frame)  # back on the red square: followed
    assert not back.held and back.hold == "" and back.box.center == pytest.approx((120.0, 120.0))


def test_a_confident_jump_is_followed_and_prove_jumps_can_be_switched_off():
    frame = _two_colour_frame()
    for prove, value in ((True, "on"), (False, "off")):
        rd, fd = Scripted("rd", offset=(120.0, 60.0)), Scripted("fd")
        t = _tracker(rd, fd, mode="rd-only", use_feedforward="off", use_recovery="off", use_sweep="off",
                     prove_jumps=value)
        t.init(frame, Box(100, 100, 40, 40))
        rec = t.step(frame)  # no bad frame before it: fast motion, followed
        assert not rec.held and rec.box.center == pytest.approx((240.0, 180.0)), prove


def test_economy_rd_frames_after_an_fd_run_check_the_fd_and_catch_up_the_rd_size():
    rd, fd = Scripted("rd"), Scripted("fd", offset=(2.0, 0.0))
    t = _tracker(rd, fd, schedule="economy", use_feedforward="off", max_fd_run=4)
    t.init(_frame(), Box(100, 100, 20, 20))
    records = [t.step(_frame()) for _ in range(12)]
    detectors = "".join(r.detector[0] for r in records)
    assert detectors.startswith("RRRF"), detectors  # three RD frames, then a probe of the FD
    after_fd = [r for prev, r in zip(records, records[1:], strict=False)
                if prev.detector == "FD" and r.detector == "RD"]
    assert after_fd and all(0.0 < r.fd_check_iou < 1.0 for r in after_fd)  # the FD ran there too
    assert all(math.isnan(r.fd_check_iou) for prev, r in zip(records, records[1:], strict=False)
               if prev.detector == "RD" and r.detector == "RD")
    # the RD is told how many frames its size is old: 1 after an RD frame, k + 1 after k FD frames
    runs = [len(run) for run in detectors.split("R") if run]
    assert max(rd.elapsed) == max(runs) + 1 and 1 in rd.elapsed
