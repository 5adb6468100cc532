"""The global sweep (hclt_cli.loop.sweep): the tile grid against hand-made cases, the
acceptance rule with a scripted RD, its place in the loop, and an end-to-end re-find of a
target that reappeared out of reach with the real ViTTrack RD and the fan search off."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hclt_cli.detectors.base import Detection
from hclt_cli.errors import ConfigError
from hclt_cli.geometry import Box
from hclt_cli.loop.budget import RDBudget
from hclt_cli.loop.loss import LossInfo
from hclt_cli.loop.record import FrameRecord
from hclt_cli.loop.recovery import DistractedSearch
from hclt_cli.loop.sweep import GlobalSweep, search_side, tile_centres
from hclt_cli.loop.tracker import HCLTracker
from hclt_cli.params import HCLTParams, RecoveryParams, SweepParams, load_profile
from hclt_cli.trackers import TrackerBuilder
from tests.test_recovery import FRAMES, HIDDEN, _table, hidden_target_clip

THETA_P = 0.6
FRAME = np.zeros((240, 320, 3), np.uint8)

UNBOUNDED = RDBudget(None, 30)
"""A budget that grants every call (and counts it)."""


# -- the tile grid ------------------------------------------------------------------------

def test_search_side_is_the_siamese_search_region_scaled():
    assert search_side((20.0, 45.0), 1.0) == pytest.approx(120.0)  # 4·sqrt(900)
    assert search_side((20.0, 45.0), 1.5) == pytest.approx(180.0)


def test_one_centred_tile_when_the_image_fits_in_one():
    assert tile_centres((320, 240), 400.0, (10.0, 10.0)) == [(160.0, 120.0)]


def test_tiles_cover_the_image_with_half_side_steps():
    """320×240 with side 100: x from 50 to 270 in ceil(220/50)+1 = 6 steps of 44, y from
    50 to 190 in ceil(140/50)+1 = 4 steps of 46.7; every pixel is within a quarter side
    of some centre on both axes (the inner half of a tile)."""
    centres = tile_centres((320, 240), 100.0, (0.0, 0.0))
    xs = sorted({c[0] for c in centres})
    ys = sorted({c[1] for c in centres})
    assert xs == pytest.approx([50, 94, 138, 182, 226, 270])
    assert ys == pytest.approx([50, 50 + 140 / 3, 50 + 280 / 3, 190])
    assert len(centres) == 24
    for px in range(0, 321, 8):
        assert min(abs(px - x) for x in xs) <= 50  # inside a tile
    for px in range(50, 271, 4):
        assert min(abs(px - x) for x in xs) <= 25  # inner half, between the outer centres


def test_tiles_are_visited_nearest_first():
    start = (300.0, 20.0)
    centres = tile_centres((320, 240), 100.0, start)
    distances = [math.dist(c, start) for c in centres]
    assert distances == sorted(distances)
    assert centres[0] == pytest.approx((270.0, 50.0))


# -- acceptance, with a scripted RD ---------------------------------------------------------

class PlacedRD:
    """Finds a target at ``target`` (score ``hit``) when it lies in the searched square,
    else answers ``miss`` at the searched centre. ``decoy`` is a second place the normal
    search re-detects on instead of the target (a wide-search hit on texture)."""

    name = "placed-rd"
    narrow_region = None

    def __init__(self, target, hit=0.8, miss=0.2, decoy=None):
        self.target, self.hit, self.miss, self.decoy = target, hit, miss, decoy
        self.calls: list[tuple[tuple[float, float], float]] = []

    def init(self, frame, box):
        pass

    def update(self, frame, box, rate=None):
        pass

    def footprint(self, box):
        return box

    def detect(self, frame, center, size, *, search_scale=1.0, elapsed=1):
        self.calls.append(((float(center[0]), float(center[1])), search_scale))
        half = search_side(size, search_scale) / 2
        if abs(center[0] - self.target[0]) <= half and abs(center[1] - self.target[1]) <= half:
            found = self.decoy if (self.decoy is not None and search_scale == 1.0) else self.target
            return Detection(Box.from_center(*found, *size), self.hit, self.hit)
        return Detection(Box.from_center(*center, *size), self.miss, self.miss)


def _sweep(rd, **values):
    sweep = GlobalSweep(rd, SweepParams(**values), THETA_P)
    sweep.reset((20.0, 20.0))  # tiles of side 120 at search_scale 1.5: 5 × 3 of them
    return sweep


CURRENT = Box.from_center(30.0, 30.0, 20.0, 20.0)


def _run(sweep, own=0.3, frames=30):
    for k in range(frames):
        result = sweep.step(FRAME, CURRENT, own, None, UNBOUNDED)
        if result.found is not None:
            return k, result
    return None, None


def test_the_sweep_finds_a_target_far_out_of_the_search_region():
    rd = PlacedRD(target=(290.0, 210.0))
    k, result = _run(_sweep(rd))
    assert result is not None
    assert result.found.center == pytest.approx((290.0, 210.0))
    assert result.q_cand == pytest.approx(min(0.8 / THETA_P, 1.0))
    # one wide search per frame, then the normal-scale look at what it found
    assert [s for _, s in rd.calls] == [1.5] * (k + 1) + [1.0]
    assert math.dist(rd.calls[-1][0], (290.0, 210.0)) < 1e-6


def test_a_place_that_does_not_clearly_beat_the_current_box_is_refused():
    rd = PlacedRD(target=(290.0, 210.0), hit=0.75)
    assert _run(_sweep(rd, margin=0.1), own=0.7) == (None, None)  # 0.75 ≤ 0.7 + 0.1
    assert _run(_sweep(rd, margin=0.1), own=0.6)[1] is not None   # 0.75 > 0.6 + 0.1


def test_a_place_below_the_floor_is_refused():
    rd = PlacedRD(target=(290.0, 210.0), hit=0.45)
    assert _run(_sweep(rd, floor=0.5), own=0.0) == (None, None)


def test_a_re_detection_back_on_the_current_box_is_refused():
    rd = PlacedRD(target=(290.0, 210.0), decoy=CURRENT.center)
    assert _run(_sweep(rd)) == (None, None)


def test_stop_starts_the_next_round_nearest_the_new_box():
    rd = PlacedRD(target=(-500.0, -500.0))
    sweep = _sweep(rd)
    sweep.step(FRAME, CURRENT, 0.3, None, UNBOUNDED)
    sweep.stop()
    far = Box.from_center(300.0, 220.0, 20.0, 20.0)
    result = sweep.step(FRAME, far, 0.3, None, UNBOUNDED)
    nearest = tile_centres((320, 240), search_side((20.0, 20.0), 1.5), far.center)[0]
    assert result.center == pytest.approx(nearest)


def test_search_scale_is_bounded():
    with pytest.raises(ConfigError):
        SweepParams(search_scale=0.5)


def test_while_lost_the_distracted_search_runs_the_sweep_and_hands_its_find_back():
    """A blank frame gives the fan no corners, so only the search's sweep can find the
    target; its find comes back through the search's hand-back (refined on the frame).
    A tile on every LOST frame here (``footed_interval`` 1): the pacing has its own test."""
    rd = PlacedRD(target=(290.0, 210.0), miss=0.1)
    search = DistractedSearch(rd, RecoveryParams(worker="inline"), THETA_P,
                              GlobalSweep(rd, SweepParams(footed_interval=1), THETA_P))
    search.start(FRAME, LossInfo(0, CURRENT, (0.0, 0.0), 0.1, 0, (20.0, 20.0)))
    found = None
    for k in range(1, 30):
        record = FrameRecord(k, 0.0, *CURRENT.as_tuple(), raw_score=0.1, q_inst=0.1)
        found = search.step(FRAME, record, UNBOUNDED)
        assert record.sweep_active and math.isfinite(record.sweep_score)
        if found is not None:
            break
    assert found is not None and found.center == pytest.approx((290.0, 210.0))
    assert record.q_cand == pytest.approx(1.0)
    assert search.failures == 0


def test_a_tile_every_other_lost_frame_while_the_loop_s_own_search_keeps_its_footing():
    sweep = GlobalSweep(PlacedRD(target=(290.0, 210.0)), SweepParams(), THETA_P)
    assert [sweep.due(k, search_shrunk=False) for k in range(6)] == [True, False] * 3
    assert all(sweep.due(k, search_shrunk=True) for k in range(6))
    every = GlobalSweep(PlacedRD(target=(290.0, 210.0)), SweepParams(footed_interval=1), THETA_P)
    assert all(every.due(k, search_shrunk=False) for k in range(6))
    with pytest.raises(ConfigError):
        SweepParams(footed_interval=0)


@pytest.mark.parametrize(("side", "tiles_every_frame"), [(20.0, False), (8.0, True)])
def test_the_distracted_search_paces_its_sweep_by_the_loop_s_own_search(side, tiles_every_frame):
    """The loss was of a 20-px box: a search still at that size has its footing (a tile on
    every other LOST frame), one shrunk to 8 px has lost it (a tile on every frame)."""
    rd = PlacedRD(target=(290.0, 210.0), miss=0.1, hit=0.1)  # nothing to find: the sweep goes on
    search = DistractedSearch(rd, RecoveryParams(worker="inline"), THETA_P, GlobalSweep(rd, SweepParams(), THETA_P))
    search.start(FRAME, LossInfo(0, CURRENT, (0.0, 0.0), 0.1, 0, (20.0, 20.0)))
    box = Box.from_center(*CURRENT.center, side, side)
    tiles, logged = [], []
    for k in range(1, 9):
        before = len(rd.calls)
        record = FrameRecord(k, 0.0, *box.as_tuple(), raw_score=0.1, q_inst=0.1)
        search.step(FRAME, record, UNBOUNDED)
        tiles.append(sum(scale > 1.0 for _, scale in rd.calls[before:]))  # the sweep's wide searches
        logged.append(int(record.sweep_active))
    assert tiles == [1] * 8 if tiles_every_frame else tiles == [0, 1] * 4
    assert logged == tiles  # the log shows a tile on the frames that searched one, only
    assert search.failures == 0


# -- in the loop ------------------------------------------------------------------------------

def _loop(miss, **values):
    """A loop whose detectors see the target at (280, 200), far from the init box at
    (40, 40), and only background (score ``miss``) around the old box; no feature points
    and no distracted search, so only the sweep can move the track."""
    rd, fd = PlacedRD(target=(280.0, 200.0), miss=miss), PlacedRD(target=(280.0, 200.0), miss=miss)
    params = HCLTParams().with_values({"use_feedforward": "off", "use_recovery": "off", "warmup_frames": 0,
                                       **values})
    tracker = HCLTracker(rd, fd, params)
    tracker.init(FRAME, Box.from_center(40.0, 40.0, 20.0, 20.0))
    return tracker, rd


def test_the_loop_sweeps_only_while_lost_and_restarts_where_it_finds_the_target():
    tracker, rd = _loop(miss=0.9, mode="rd-only", n_bad=3, footed_interval=1)
    confident = [tracker.step(FRAME) for _ in range(3)]
    assert not any(r.sweep_active for r in confident)  # on target: no extra RD call
    rd.miss = 0.1  # the target is gone from the old place
    records = [tracker.step(FRAME) for _ in range(40)]
    swept = [r for r in records if r.swept]
    assert swept, "the sweep never moved the track"
    first = swept[0]
    before = records[:records.index(first)]
    assert first.sweep_active and all(r.sweep_active == (r.state == "LOST") for r in before)
    assert any(r.state == "NORMAL" and r.q_inst < 0.3 for r in before)  # bad but not lost: no sweep
    assert first.box.center == pytest.approx((280.0, 200.0))
    assert first.state == "NORMAL"
    after = records[records.index(first) + 1:]
    assert after and all(r.box.center == pytest.approx((280.0, 200.0)) for r in after)
    assert not after[-1].sweep_active  # back on target: the sweep stopped


def test_the_loop_s_own_sweep_leaves_every_other_lost_frame_to_its_search_at_the_last_box():
    tracker, rd = _loop(miss=0.9, mode="rd-only", n_bad=3)
    for _ in range(3):
        tracker.step(FRAME)
    rd.miss, rd.hit = 0.1, 0.1  # gone from the old place, and nowhere clearly better
    lost = [r for r in (tracker.step(FRAME) for _ in range(20)) if r.state == "LOST"]
    assert len(lost) >= 10 and all(r.w == pytest.approx(20.0) for r in lost)  # the search keeps its size
    tiles = [r.sweep_active for r in lost]
    assert tiles[0::2] != tiles[1::2] and all(a != b for a, b in zip(tiles, tiles[1:], strict=False))


def test_the_sweep_can_be_switched_off():
    tracker, _ = _loop(miss=0.1, use_sweep="off")
    records = [tracker.step(FRAME) for _ in range(30)]
    assert not any(r.sweep_active or r.swept for r in records)


# -- end to end ---------------------------------------------------------------------------------

@pytest.mark.slow
def test_the_sweep_alone_re_finds_a_target_that_reappeared_out_of_reach(model_dir):
    """The recovery test's clip (the target vanishes and reappears 130 px away, beyond
    the coasting search window), with the distracted search off: only the sweep can find
    it, and it must, and stay on it. NanoTrack v2, whose checks of the FD's doubts search
    at the last box: LightFC's narrow checks, where they are on, search where the FD did,
    and its loop's own search finds the target on the frame it reappears, before any
    sweep (below)."""
    frames, truth = hidden_target_clip()
    params = load_profile("pc").params({"use_recovery": "off", "rd": "nanotrack-v2"})
    tracker = TrackerBuilder(model_dir).hybrid(params, params.runtime.config())
    tracker.init(frames[0], truth[0])
    records = [tracker.step(frames[k]) for k in range(1, FRAMES)]
    table = _table(records, truth)
    swept = [r for r in records if r.swept and r.frame >= HIDDEN.stop]
    assert swept, f"the sweep never re-found the target\n{table}"
    at = swept[0].frame
    assert records[at - 1].box.iou(truth[at]) > 0.5, f"swept off the target\n{table}"
    after = [records[k - 1].box.iou(truth[k]) > 0.5 for k in range(at, FRAMES)]
    assert sum(after) >= 0.8 * len(after), f"on target on {sum(after)} of {len(after)} frames after\n{table}"


@pytest.mark.slow
def test_lightfc_s_narrow_checks_find_the_reappeared_target_without_the_sweep(model_dir):
    """The same clip with LightFC and its narrow checks on: its checks of the FD's doubts
    search where the FD did, and the loop's own search finds the target back on the frame
    it reappears."""
    frames, truth = hidden_target_clip()
    params = load_profile("pc").params({"use_recovery": "off", "narrow_checks": "on"})
    tracker = TrackerBuilder(model_dir).hybrid(params, params.runtime.config())
    tracker.init(frames[0], truth[0])
    records = [tracker.step(frames[k]) for k in range(1, FRAMES)]
    back = records[HIDDEN.stop - 1]
    assert back.frame == HIDDEN.stop and back.state == "NORMAL" and not back.swept, _table(records, truth)
    assert back.box.iou(truth[HIDDEN.stop]) > 0.5, _table(records, truth)


# -- what the logs show ---------------------------------------------------------------------

def test_the_tile_is_drawn_only_while_the_sweep_runs():
    from hclt_cli.io.draw import CYAN, draw_record
    from hclt_cli.io.overlays import sweep_tile

    idle = FrameRecord(5, 0.0, 100, 100, 20, 20, sweep_cx=160.0, sweep_cy=120.0, sweep_side=60.0)
    assert sweep_tile(idle) is None
    active = FrameRecord(5, 0.0, 100, 100, 20, 20, sweep_active=True, sweep_cx=160.0, sweep_cy=120.0,
                         sweep_side=60.0)
    assert sweep_tile(active) == [(130.0, 90.0), (190.0, 90.0), (190.0, 150.0), (130.0, 150.0)]
    top_edge, right_edge = (slice(89, 92), slice(140, 180)), (slice(100, 140), slice(189, 192))
    drawn = draw_record(FRAME, active)
    for region in (top_edge, right_edge):
        lit = drawn[region].reshape(-1, 3)
        assert np.abs(lit.max(axis=0).astype(int) - CYAN).max() <= 30  # the tile's colour, anti-aliased
    assert not draw_record(FRAME, idle)[top_edge].any()


def test_the_recovery_p95_ratio_compares_lost_frames_with_confident_ones():
    """Sweep frames in NORMAL carry an extra RD call; counted as "normal" they would make
    the LOST frames look cheap, so the ratio's baseline leaves them out."""
    from hclt_cli.io.fps_report import CONFIDENT, RecordSummary, build_report
    from hclt_cli.run_stats import RunStats

    summary, stats = RecordSummary(), RunStats()
    for k in range(40):
        summary.add(FrameRecord(k, 0.0, state="NORMAL", detector="RD", t_step_ms=4.0))
        summary.add(FrameRecord(k, 0.0, state="NORMAL", detector="RD", t_step_ms=8.0, sweep_active=True))
        summary.add(FrameRecord(k, 0.0, state="LOST", detector="RD", t_step_ms=5.0))
    report = build_report(stats, summary, source="test", profile="pc", params={})
    assert report["recovery_p95_ratio"] == pytest.approx(5.0 / 4.0)
    assert report["step_ms_by_state"][CONFIDENT]["p95"] == pytest.approx(4.0)
    assert report["step_ms_by_state"]["NORMAL"]["p95"] == pytest.approx(8.0)


