"""The distracted search (DESIGN.md §3): the search state's mechanics with a scripted RD on
synthetic frames whose motion is known, the worker thread's contract with the loop, and
an end-to-end recovery of a hidden target by the real loop (ViTTrack RD, KCF FD)."""

from __future__ import annotations

import importlib.util
import math
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from hclt_cli.detectors.base import Detection
from hclt_cli.geometry import Box
from hclt_cli.loop.budget import RDBudget
from hclt_cli.loop.corners import StrongestCorners
from hclt_cli.loop.loss import LossInfo
from hclt_cli.loop.record import FrameRecord
from hclt_cli.loop.recovery import DistractedSearch, SearchState, _strongest_corners, lk_chain
from hclt_cli.loop.search_geometry import carry_along, fan_at, fan_mask
from hclt_cli.loop.tracker import HCLTracker
from hclt_cli.params import HCLTParams, RecoveryParams, load_profile
from hclt_cli.trackers import TrackerBuilder

REPO = Path(__file__).resolve().parents[1]
THETA_P = 0.6

UNBOUNDED = RDBudget(None, 30)
"""A budget that grants every call (and counts it)."""


# -- a scene whose motion is known ----------------------------------------------------------

def frame_key(frame: np.ndarray) -> bytes:
    """A frame known by its pixels, not its identity: the search keeps copies of the
    frames it is handed (a caller may reuse one buffer), so ``id()`` no longer finds them."""
    return frame.tobytes()


class Scene:
    """Three textured 32×32 patches on flat gray (so each patch is one corner cluster);
    the whole view translates by ``shift`` px per frame. Patch 0 is the target."""

    W, H = 320, 240
    ORIGIN = (60, 60)
    """Where frame 0's view starts on the canvas."""
    PATCHES = ((160, 160), (280, 160), (220, 240))
    """Patch centres on the canvas: (100, 100), (220, 100), (160, 180) in frame 0."""
    SIZE = 32

    def __init__(self, shift=(3, 2), frames=16, seed=0):
        rng = np.random.default_rng(seed)
        canvas = np.full((self.H + 120, self.W + 120, 3), 110, np.uint8)
        half = self.SIZE // 2
        for cx, cy in self.PATCHES:
            noise = (rng.random((self.SIZE, self.SIZE, 3)) * 255).astype(np.uint8)
            patch = cv2.GaussianBlur(noise, (3, 3), 0)
            canvas[cy - half:cy + half, cx - half:cx + half] = patch
        self.shift = shift
        ox, oy = self.ORIGIN
        self.frames = []
        for k in range(frames):
            x, y = ox - k * shift[0], oy - k * shift[1]
            self.frames.append(canvas[y:y + self.H, x:x + self.W].copy())
        self._index = {frame_key(f): k for k, f in enumerate(self.frames)}

    def pos(self, k, patch=0):
        """Centre of a patch in frame ``k``."""
        cx, cy = self.PATCHES[patch]
        return (cx - self.ORIGIN[0] + k * self.shift[0], cy - self.ORIGIN[1] + k * self.shift[1])

    def index(self, frame):
        return self._index.get(frame_key(frame))

    def target_of(self, frame):
        k = self.index(frame)
        return None if k is None else self.pos(k)


class TargetRD:
    """A scripted RD: it finds the target (score ``hit``, box on the target) when the
    searched centre is within ``reach`` of the target's position in the frame it is given,
    and answers ``miss`` at the searched centre otherwise. Optionally slow (``delay``),
    failing (the first ``fail`` calls raise), or held at a gate until released."""

    name = "scripted-rd"
    narrow_region = None

    def __init__(self, target_of, hit=THETA_P, miss=0.1, reach=20.0, delay=0.0, fail=0, gate=None):
        self.target_of, self.hit, self.miss, self.reach = target_of, hit, miss, reach
        self.delay, self.fail, self.gate = delay, fail, gate
        self.calls: list[tuple[int, tuple[float, float]]] = []
        self.threads: list[str] = []
        self.entered = threading.Event()
        self.busy = False
        self.returned = 0

    def init(self, frame, box):
        pass

    def update(self, frame, box, rate=None):
        pass

    def footprint(self, box):
        return box

    def detect(self, frame, center, size, *, search_scale=1.0, elapsed=1):
        self.calls.append((frame_key(frame), (float(center[0]), float(center[1]))))
        self.threads.append(threading.current_thread().name)
        self.busy = True
        try:
            self.entered.set()
            if self.gate is not None:
                assert self.gate.wait(10), "gate never opened"
            if self.delay:
                time.sleep(self.delay)
            if self.fail > 0:
                self.fail -= 1
                raise RuntimeError("boom")
            target = self.target_of(frame)
            if target is not None and math.dist(center, target) <= self.reach:
                return Detection(Box.from_center(*target, *size), self.hit, self.hit)
            return Detection(Box.from_center(*center, *size), self.miss, self.miss)
        finally:
            self.busy = False
            self.returned += 1


def _loss(center=(160.0, 130.0), velocity=(0.0, 0.0), best=0.0):
    """A still target (full-disc fan of radius 45·(2 + 0.5·k) ≥ 113 px around ``center``,
    which holds all three patches)."""
    box = Box.from_center(*center, Scene.SIZE, Scene.SIZE)
    return LossInfo(frame=0, box=box, velocity=velocity, best_quality=best)


def _state(scene, rd, **values):
    params = RecoveryParams(**values)
    return SearchState(rd, params, THETA_P, _loss(), (Scene.W, Scene.H))


def _patch_of(scene, key, center):
    """Which patch a verified centre is on (within 8 px), in the frame it was verified on."""
    k = scene._index[key]
    hits = [i for i in range(3) if math.dist(center, scene.pos(k, i)) < 8.0]
    return hits[0] if hits else None


# -- SearchState --------------------------------------------------------------------------

def test_scene_gives_one_cluster_per_patch():
    """The set-up the other tests rely on: each buffered frame's candidates are the three
    patches, nearest to the fan's apex (160, 130) first: patch 2 (52 px), 0 (64), 1 (69)."""
    scene = Scene()
    rd = TargetRD(scene.target_of)
    state = _state(scene, rd)
    for k in range(1, 6):
        state.add_frame(scene.frames[k])
    state.evaluate_one(0.0, UNBOUNDED)
    oldest = state.buffer[0]
    assert scene.index(oldest.image) == 1 and len(oldest.clusters) == 3
    centroids = [oldest.points[g].mean(axis=0) for g in oldest.clusters]
    assert [_patch_of(scene, frame_key(oldest.image), c) for c in centroids] == [2, 0, 1]


def test_nothing_is_evaluated_before_min_buffered_frames():
    scene = Scene()
    rd = TargetRD(scene.target_of)
    state = _state(scene, rd, min_buffered=5)
    for k in range(1, 5):
        state.add_frame(scene.frames[k])
        assert state.evaluate_one(0.0, UNBOUNDED) is None
    assert rd.calls == [] and state.tried == 0 and state.last is None
    state.add_frame(scene.frames[5])
    state.evaluate_one(0.0, UNBOUNDED)
    assert len(rd.calls) == 1 and state.tried == 1


def test_clusters_of_the_oldest_frame_are_verified_one_per_call():
    scene = Scene()
    rd = TargetRD(scene.target_of, miss=0.1, hit=0.1)  # nothing is ever good enough
    state = _state(scene, rd)
    for k in range(1, 6):
        state.add_frame(scene.frames[k])
    first = scene.frames[1]
    for n in range(1, 4):
        assert state.evaluate_one(0.0, UNBOUNDED) is None
        assert len(rd.calls) == n and state.tried == n
    assert [c[0] for c in rd.calls] == [frame_key(first)] * 3
    assert [_patch_of(scene, *c) for c in rd.calls] == [2, 0, 1]
    # the candidate the search reports is the centre the RD searched
    assert state.last.center == pytest.approx(rd.calls[-1][1])
    # frame 1 is used up; the next verification is the nearest cluster of frame 2
    state.add_frame(scene.frames[6])
    for _ in range(3):
        if len(rd.calls) > 3:
            break
        state.evaluate_one(0.0, UNBOUNDED)
    assert scene.index(state.buffer[0].image) == 2
    assert rd.calls[3][0] == frame_key(scene.frames[2]) and _patch_of(scene, *rd.calls[3]) == 2


def test_no_frame_passes_without_a_verification_while_clusters_remain():
    """DESIGN.md §3: one cluster centroid is verified per frame. With three clusters per
    buffered frame, 12 frames of search after the first 5 must make 12 RD calls; a frame
    spent only on discarding a used-up buffered frame delays the recovery by a frame for
    every buffered frame."""
    scene = Scene(frames=20)
    rd = TargetRD(scene.target_of, hit=0.1)
    state = _state(scene, rd)
    for k in range(1, 5):
        state.add_frame(scene.frames[k])
        state.evaluate_one(0.0, UNBOUNDED)
    for k in range(5, 17):
        state.add_frame(scene.frames[k])
        state.evaluate_one(0.0, UNBOUNDED)
    assert len(rd.calls) == 12, f"{12 - len(rd.calls)} of 12 frames verified no candidate"


def test_a_candidate_below_accept_min_is_refused():
    scene = Scene()
    weak = 0.9 * RecoveryParams().accept_min  # Q_cand on the target
    rd = TargetRD(scene.target_of, hit=weak * THETA_P)
    state = _state(scene, rd)
    for k in range(1, 6):
        state.add_frame(scene.frames[k])
    results = [state.evaluate_one(0.0, UNBOUNDED) for _ in range(3)]  # patches 2, 0 (the target), 1
    assert results == [None, None, None]
    assert _patch_of(scene, *rd.calls[1]) == 0
    assert state.best_q_cand == pytest.approx(weak)
    assert state.last.accepted is False


@pytest.mark.parametrize(("best", "taken"), [(0.95, False), (0.85, True)])
def test_a_candidate_must_beat_the_best_quality_of_the_loss(best, taken):
    scene = Scene()
    rd = TargetRD(scene.target_of, hit=0.9 * THETA_P)  # Q_cand = 0.9 on the target
    state = _state(scene, rd, accept_min=0.5)
    for k in range(1, 6):
        state.add_frame(scene.frames[k])
    assert state.evaluate_one(best, UNBOUNDED) is None  # patch 2: a miss either way
    found = state.evaluate_one(best, UNBOUNDED)  # patch 0: the target, Q_cand = 0.9
    assert _patch_of(scene, *rd.calls[1]) == 0 and state.last.q_cand == pytest.approx(0.9)
    assert (found is not None) is taken and state.last.accepted is taken


@pytest.mark.parametrize(("detector", "held", "taken"), [("RD", False, False), ("RD", True, True), ("FD", False, True)])
def test_a_place_found_must_be_surer_than_the_loops_own_rd_box_on_the_same_frame(detector, held, taken):
    """While LOST the loop's own RD detections are 0.95 sure of their box (``c_term``), but
    the appearance and retention factors hold their ``Q_inst`` at 0.45. A place the RD is
    only 0.9 sure of on the same frame must not take the track: it would jump off the
    target it was following. Against an FD box (or a held one) the loss's ``Q_inst`` is
    the bar, which 0.9 beats."""
    scene = Scene(shift=(0, 0))
    rd = TargetRD(scene.target_of, hit=0.9 * THETA_P)  # Q_cand = 0.9 on the target
    search = DistractedSearch(rd, RecoveryParams(worker="inline", accept_min=0.5), THETA_P)
    search.start(scene.frames[0], _loss())
    found = []
    for k in range(1, 12):
        record = FrameRecord(k, detector=detector, held=held, c_term=0.95, q_inst=0.45)
        box = search.step(scene.frames[k], record, UNBOUNDED)
        if box is not None:
            found.append(box)
    assert any(_patch_of(scene, key, c) == 0 for key, c in rd.calls)  # the target was verified
    assert bool(found) is taken


def test_an_accepted_candidate_is_carried_to_the_newest_buffered_frame():
    """Found in buffered frame 1 at the target; the view moves (3, 2) px per frame, so in
    the newest buffered frame (8) it is 7·(3, 2) = (21, 14) px further."""
    scene = Scene(shift=(3, 2))
    rd = TargetRD(scene.target_of)
    state = _state(scene, rd)
    for k in range(1, 9):
        state.add_frame(scene.frames[k])
    assert state.evaluate_one(0.0, UNBOUNDED) is None  # patch 2
    box = state.evaluate_one(0.0, UNBOUNDED)  # patch 0, the target
    assert box is not None
    assert rd.calls[1][0] == frame_key(scene.frames[1])
    assert box.center == pytest.approx(scene.pos(8), abs=1.0)
    assert box.size == pytest.approx((Scene.SIZE, Scene.SIZE))  # the size at loss


def test_lk_chain_carries_a_box_along_a_translation():
    scene = Scene(shift=(2, 1))
    grays = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in scene.frames[:7]]
    box = Box.from_center(*scene.pos(0), Scene.SIZE, Scene.SIZE)
    links = lk_chain(grays, box, 1.0)
    assert len(links) == 6
    assert carry_along(box.center, links, radius=Scene.SIZE) == pytest.approx(scene.pos(6), abs=0.5)
    # on half-size working images the result is the same, in frame coordinates
    small = [cv2.resize(g, (Scene.W // 2, Scene.H // 2), interpolation=cv2.INTER_AREA)
             for g in grays]
    carried = carry_along(box.center, lk_chain(small, box, 0.5), radius=Scene.SIZE)
    assert carried == pytest.approx(scene.pos(6), abs=1.0)


def test_the_buffer_never_exceeds_buffer_frames():
    scene = Scene(shift=(1, 1), frames=30)
    rd = TargetRD(scene.target_of, hit=0.1)
    state = _state(scene, rd, buffer_frames=6, min_buffered=5)
    for k in range(1, 30):
        state.add_frame(scene.frames[k])
        assert len(state.buffer) <= 6
        state.evaluate_one(0.0, UNBOUNDED)
        assert len(state.buffer) <= 6
    # never evaluates: only the bound pops
    idle = _state(scene, rd, buffer_frames=6, min_buffered=6)
    for k in range(1, 30):
        idle.add_frame(scene.frames[k])
    assert [scene.index(b.image) for b in idle.buffer] == list(range(24, 30))


def test_corners_are_found_only_on_the_frames_the_search_evaluates():
    """A long loss buffers more frames than the search verifies (here it gets a turn on
    every third frame only, as where the sweep takes the others): the frames that leave
    the buffer unevaluated never cost their FAST corners or their gray copy."""
    scene = Scene(shift=(1, 1), frames=30)
    rd = TargetRD(scene.target_of, hit=0.1)
    state = _state(scene, rd, buffer_frames=6, min_buffered=5)
    seen = {}
    for k in range(1, 30):
        state.add_frame(scene.frames[k])
        seen.update({scene.index(b.image): b for b in state.buffer})
        if k % 3 == 0:
            state.evaluate_one(0.0, UNBOUNDED)
    evaluated = [b for b in seen.values() if b.clusters is not None]
    still_in = {id(b) for b in state.buffer}
    skipped = [b for b in seen.values() if b.clusters is None and id(b) not in still_in]
    assert len(evaluated) >= 5 and len(skipped) >= 10
    assert all(b.points is not None for b in evaluated)
    assert all(b.points is None and b.gray is None for b in skipped)


@pytest.mark.parametrize("center, speed", [((160.0, 120.0), (6.0, 2.0)), ((3.0, 236.0), (-5.0, 4.0)),
                                           ((300.0, 10.0), (0.0, 0.0))])
def test_fan_corners_are_those_fast_finds_on_the_whole_image(center, speed):
    """The search runs FAST on the fan's bounding square only: the same corners, scores
    and order as FAST on the whole image with the fan's mask, also where the fan is cut
    by the image's edge."""
    rng = np.random.default_rng(7)
    gray = cv2.GaussianBlur(rng.integers(0, 256, (240, 320), np.uint8), (3, 3), 0)
    fast = cv2.FastFeatureDetector.create(12, nonmaxSuppression=True)
    fan = fan_at(4, center, speed, 30.0, 400.0, (320, 240), RecoveryParams())
    assert not fan.whole_image
    limit = 80
    whole = sorted(fast.detect(gray, fan_mask(fan, gray.shape)), key=lambda kp: -kp.response)[:limit]
    expected = np.array([kp.pt for kp in whole], np.float32).reshape(-1, 2)
    assert len(expected) >= 20
    np.testing.assert_array_equal(_strongest_corners(StrongestCorners(12), gray, fan, 1.0, limit), expected)


# -- DistractedSearch on its worker thread --------------------------------------------------

def _wait(condition, timeout=5.0):
    end = time.perf_counter() + timeout
    while time.perf_counter() < end:
        if condition():
            return True
        time.sleep(0.002)
    return condition()


def _thread_search(rd, **values):
    return DistractedSearch(rd, RecoveryParams(worker="thread", **values), THETA_P)


def test_step_does_not_wait_for_a_slow_rd():
    """The worker's RD call is held until the test lets it go: every step returns while it
    is still inside that call. (A step that waited for the RD would hang until the gate's
    own ten-second limit, and the RD would have returned by then.)"""
    scene = Scene(shift=(0, 0), frames=1)
    frame = scene.frames[0]
    gate = threading.Event()
    rd = TargetRD(lambda f: None, gate=gate)  # never finds anything
    search = _thread_search(rd)
    try:
        search.start(frame, _loss())
        i = 0
        while not rd.entered.is_set() and i < 500:  # the worker takes a frame and calls the RD
            i += 1
            assert search.step(frame, FrameRecord(i), UNBOUNDED) is None
            rd.entered.wait(0.01)
        assert rd.entered.is_set(), "the worker never called the RD: the test proves nothing"
        for _ in range(25):
            i += 1
            assert search.step(frame, FrameRecord(i), UNBOUNDED) is None
        assert rd.busy and rd.returned == 0  # all 25 steps went by inside one RD call
        gate.set()
        assert _wait(lambda: rd.returned >= 1)
        assert set(rd.threads) == {"hclt-recovery"}
    finally:
        gate.set()
        search.close()


def test_a_failing_rd_is_counted_and_the_search_goes_on():
    scene = Scene(shift=(0, 0), frames=1)
    frame = scene.frames[0]
    rd = TargetRD(scene.target_of, fail=2)
    search = _thread_search(rd)
    found = None
    try:
        search.start(frame, _loss())
        end = time.perf_counter() + 5.0
        i = 0
        while found is None and time.perf_counter() < end:
            i += 1
            rec = FrameRecord(i)
            found = search.step(frame, rec, UNBOUNDED)
            time.sleep(0.005)
        assert search.failures == 2 and search.last_error == "RuntimeError: boom"
        assert rec.recovery_failures == 2
        assert found is not None, "the search stopped after the failures"
        assert found.center == pytest.approx(scene.pos(0), abs=1.0)
    finally:
        search.close()


def test_a_failing_search_never_reaches_the_loop():
    """Inline, inside the real loop: the search's RD raises on every call; the loop keeps
    emitting LOST records that count the failures."""
    scene = Scene(shift=(0, 0), frames=1)
    frame = scene.frames[0]

    class Loop(TargetRD):  # the loop's own RD and FD: a weak answer every time
        def __init__(self):
            super().__init__(lambda f: None, miss=0.05)

    failing = TargetRD(lambda f: None, fail=10**6)
    search = DistractedSearch(failing, RecoveryParams(worker="inline"), THETA_P)
    params = HCLTParams().with_values({"warmup_frames": 0, "n_bad": 2, "use_feedforward": "off"})
    loop = HCLTracker(Loop(), Loop(), params, recovery=search)
    loop.init(frame, Box(100, 100, 32, 32))
    records = [loop.step(frame) for _ in range(20)]
    lost = [r for r in records if r.state == "LOST"]
    assert len(lost) >= 15 and all(r.recovery_active for r in lost)
    assert records[-1].recovery_failures == search.failures > 0
    loop.close()


def test_stop_drops_a_pending_result_of_the_old_loss():
    """The worker is inside a verification of loss A when the loop stops A and starts B;
    the candidate it then accepts belongs to A and must not be handed back during B."""
    scene = Scene(shift=(0, 0), frames=1)
    frame = scene.frames[0]
    gate = threading.Event()
    rd = TargetRD(lambda f: scene.pos(0, 2), gate=gate)  # the first candidate (patch 2) is a hit
    search = _thread_search(rd)
    try:
        search.start(frame, _loss())
        i = 0
        while not rd.entered.is_set() and i < 500:
            i += 1
            assert search.step(frame, FrameRecord(i), UNBOUNDED) is None
            time.sleep(0.005)
        assert rd.entered.is_set()
        search.stop()
        search.start(frame, _loss(center=(60.0, 60.0)))
        gate.set()
        assert _wait(lambda: rd.returned >= 1 and search._found.qsize() >= 1), \
            "loss A's search found nothing"
        assert search.step(frame, FrameRecord(i + 1), UNBOUNDED) is None
        assert len(rd.calls) == 1  # no refinement of A's box on the main thread either
    finally:
        gate.set()
        search.close()


def test_close_ends_the_worker_thread():
    scene = Scene(shift=(0, 0), frames=1)
    frame = scene.frames[0]
    rd = TargetRD(lambda f: None, delay=0.05)
    search = _thread_search(rd)
    search.start(frame, _loss())
    for i in range(8):
        search.step(frame, FrameRecord(i + 1), UNBOUNDED)
        time.sleep(0.005)
    worker = search._thread
    assert worker is not None and worker.is_alive()
    search.close()
    assert not worker.is_alive()
    search.close()  # idempotent
    assert search.step(frame, FrameRecord(99), UNBOUNDED) is None


def test_the_fan_counts_every_frame_since_the_loss_even_when_the_worker_skips_frames():
    """DESIGN.md §3: the fan's apex is ``p_loss + v_loss·k`` with k the frames since the
    loss. A busy worker skips frames (the loop never waits), but the frames still pass:
    the fan of the n-th frame handed over must be the fan of k = n."""
    scene = Scene(shift=(0, 0), frames=1)
    frame = scene.frames[0]
    gate = threading.Event()
    rd = TargetRD(lambda f: None, gate=gate)
    search = _thread_search(rd)
    searched: list[int] = []  # k of each frame the worker finished searching
    search_one = search._search
    search._search = lambda work: (search_one(work), searched.append(work.k))
    p_loss, v = (160.0, 130.0), (2.0, 0.0)
    try:
        search.start(frame, _loss(center=p_loss, velocity=v))
        n = 0
        while not rd.entered.is_set() and n < 500:
            n += 1
            search.step(frame, FrameRecord(n), UNBOUNDED)
            rd.entered.wait(0.005)
        for _ in range(10):  # the worker is held inside a verification: these are skipped
            n += 1
            search.step(frame, FrameRecord(n), UNBOUNDED)
        gate.set()
        assert _wait(lambda: searched[-1:] == [n]), searched  # the last frame handed over, searched
        rec = FrameRecord(n + 1)
        search.step(frame, rec, UNBOUNDED)
        assert rec.fan_cx >= p_loss[0] + v[0] * n - 1e-6, (
            f"fan apex at x = {rec.fan_cx:.0f}, i.e. k = {(rec.fan_cx - p_loss[0]) / v[0]:.0f}, "
            f"after {n} frames")
    finally:
        gate.set()
        search.close()


# -- end to end: the real loop re-finds a hidden target --------------------------------------

def _make_sample():
    path = REPO / "samples" / "make_sample.py"
    spec = importlib.util.spec_from_file_location("make_sample", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


FRAMES = 100
HIDDEN = range(30, 45)
"""Frames on which the target is painted over (not drawn: only background there)."""


def _target_box(k, size):
    """Moves right 2.5 px/frame from (80, 150); after the hiding it is somewhere else:
    (250, 60), 100 px right and 90 px up of where it vanished, drifting down-right. That
    is beyond the coasting search window (4·sqrt(w·h) ≈ 150 px wide around ≈ (190, 150)),
    so only the distracted search can find it."""
    w, h = size
    if k < HIDDEN.stop:
        cx, cy = 80 + 2.5 * k, 150.0
    else:
        cx, cy = 250 + 0.8 * (k - HIDDEN.stop), 60 + 0.6 * (k - HIDDEN.stop)
    return Box.from_center(cx, cy, w, h)


def hidden_target_clip(seed=7):
    """The sample generator's background, clutter and target texture; the target moves,
    is hidden for 15 frames and re-appears after a jump. Frames (BGR uint8) and ground
    truth (None while hidden)."""
    ms = _make_sample()
    rng = np.random.default_rng(seed)
    background = ms.clutter(rng, ms.smooth_noise(rng, ms.HEIGHT, ms.WIDTH), 260)
    texture = ms.object_texture(rng)
    frames, truth = [], []
    for k in range(FRAMES):
        image = background.copy()
        if k in HIDDEN:
            truth.append(None)
        else:
            box = _target_box(k, ms.OBJECT_SIZE)
            ms.paste(image, texture, box.as_tuple())
            truth.append(box)
        frames.append(np.clip(image * 255 + 0.5, 0, 255).astype(np.uint8))
    return frames, truth


def _table(records, truth):
    rows = ["frame state  q_inst tried q_cand best_q  iou"]
    for r in records:
        gt = truth[r.frame]
        iou = r.box.iou(gt) if gt is not None else math.nan
        rows.append(f"{r.frame:5d} {r.state:6s} {r.q_inst:6.2f} {r.candidates_tried:5d} "
                    f"{r.q_cand:6.2f} {r.best_q_cand:6.2f} {iou:5.2f}"
                    f"{'  recovered' if r.recovered else ''}")
    return "\n".join(rows)


@pytest.mark.slow
def test_a_hidden_target_is_recovered_after_it_reappears_elsewhere(model_dir):
    """The distracted search on its own: the global sweep, which would find the target
    first (tests/test_sweep.py), is off."""
    frames, truth = hidden_target_clip()
    params = load_profile("pc").params({"recovery.worker": "inline", "use_sweep": "off"})
    tracker = TrackerBuilder(model_dir).hybrid(params, params.runtime.config())
    try:
        tracker.init(frames[0], truth[0])
        records = [tracker.step(frames[k]) for k in range(1, FRAMES)]
    finally:
        tracker.close()
    table = _table(records, truth)
    by_frame = {r.frame: r for r in records}

    lost = [r for r in records if r.state == "LOST"]
    assert any(r.frame in HIDDEN for r in lost), f"never LOST while hidden\n{table}"
    assert min(r.frame for r in lost) >= HIDDEN.start, f"LOST before the target was hidden\n{table}"
    for r in lost:
        assert r.recovery_active, f"frame {r.frame}: LOST without recovery\n{table}"
        fan = (r.fan_cx, r.fan_cy, r.fan_theta, r.fan_half_angle, r.fan_radius)
        assert all(math.isfinite(v) for v in fan), f"frame {r.frame}: no fan in the record\n{table}"
        assert r.fan_radius > 0 and 0 < r.fan_half_angle <= math.pi

    recovered = [r.frame for r in records if r.recovered]
    assert recovered, f"never recovered\n{table}"
    assert recovered[0] >= HIDDEN.stop, \
        f"'recovered' at frame {recovered[0]}, while the target was hidden\n{table}"
    at = recovered[0]
    assert by_frame[at].box.iou(truth[at]) > 0.5, f"recovered off the target\n{table}"
    after = [by_frame[k].box.iou(truth[k]) > 0.5 for k in range(at, FRAMES)]
    assert sum(after) >= 0.8 * len(after), \
        f"on target on {sum(after)} of {len(after)} frames after recovery\n{table}"


@pytest.mark.slow
def test_the_threaded_search_recovers_a_hidden_target_without_failures(model_dir):
    """The same clip with the search on its worker thread (the sweep off again): the
    worker's verifications must work (no failure counted) and hand the target back. The
    loop goes on while the worker searches, but hands over the next frame only once the
    worker has taken the last one: paced by a clock instead, a busy machine made the
    worker skip frames, and whether it found the target before the clip ended depended
    on how many."""
    frames, truth = hidden_target_clip()
    params = load_profile("pc").params({"use_sweep": "off"})
    assert params.recovery.worker == "thread"
    tracker = TrackerBuilder(model_dir).hybrid(params, params.runtime.config())
    try:
        tracker.init(frames[0], truth[0])
        records = []
        for k in range(1, FRAMES):
            records.append(tracker.step(frames[k]))
            assert _wait(tracker.recovery._inbox.empty, timeout=60)  # taken, not necessarily searched
    finally:
        tracker.close()
    table = _table(records, truth)
    assert max(r.recovery_failures for r in records) == 0, f"the search failed\n{table}"
    recovered = [r for r in records if r.recovered]
    assert recovered and recovered[0].frame >= HIDDEN.stop, f"no recovery after the reappearance\n{table}"
    assert recovered[0].box.iou(truth[recovered[0].frame]) > 0.5, f"recovered off the target\n{table}"
