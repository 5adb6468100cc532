"""The distracted search: re-finding a LOST target beside the main loop (paper §3.4.2).

From the loss on, every frame adds to a bounded buffer, with its fan
(:mod:`hclt_cli.loop.search_geometry`); its FAST corners inside the fan, and the
downscaled gray copy they and the Lucas–Kanade chain between buffered frames are found
on, are made when the frame is first evaluated. Once ``min_buffered`` frames are in, the oldest buffered frame's corners
are clustered (``ε = sqrt(w·h)`` of the target at loss) and one cluster per frame is
verified by the RD, on that frame, at the cluster centroid with the target size at loss:
``Q_cand = clip(c_det/θ_p, 0, 1)``. A candidate that beats the best quality seen during
the loss (and reaches ``accept_min``) is carried to the newest buffered frame along an
LK chain through the buffered frames (built for that candidate, from corners around it),
refined there by one more RD detection on the current frame, and handed back to the loop
unless the loop's own RD detection on that frame was at least as sure of its own box.
When a frame's clusters are used up it leaves the buffer; the next oldest is evaluated;
frames keep accumulating meanwhile.

The search state (:class:`SearchState`) is plain single-threaded code. :class:`DistractedSearch`
runs it either on a worker thread — the loop hands over the newest frame and never waits,
so a slow search skips frames instead of delaying the loop — or inline, so that an
evaluation is reproducible. A failure inside the search is counted, kept for the report,
and the search starts over on the next frame; it never reaches the loop.
"""

from __future__ import annotations

import itertools
import math
import queue
import threading
from dataclasses import dataclass, field

import cv2
import numpy as np

from hclt_cli.detectors.base import Frame, ReliableDetector
from hclt_cli.geometry import Box
from hclt_cli.loop.budget import Cause, RDBudget
from hclt_cli.loop.corners import StrongestCorners
from hclt_cli.loop.loss import LossInfo
from hclt_cli.loop.record import FrameRecord
from hclt_cli.loop.search_geometry import Fan, Link, carry, carry_along, cluster_points, fan_at, fan_mask
from hclt_cli.loop.sweep import GlobalSweep, SweepResult
from hclt_cli.loop.switching import Choice
from hclt_cli.params import RecoveryParams


@dataclass(frozen=True, slots=True)
class _Work:
    """One LOST frame handed to the search, with what the loop knew on it."""

    generation: int
    frame: Frame
    best_quality: float
    k: int
    box: Box
    """The loop's box on that frame (the sweep does not move the track onto it)."""
    confidence: float
    """The confidence of the loop's detection there, which a sweep tile must clearly beat."""
    budget: RDBudget
    """Grants the search's RD calls."""


@dataclass
class _Buffered:
    """A frame of the loss in the buffer. Its gray copy and its corners are made when
    first needed: in a long loss most frames leave the buffer before they are evaluated,
    and only an accepted candidate's LK chain needs the gray copies of all of them."""

    image: Frame
    """The full frame, for the RD's verification."""
    fan: Fan
    """The fan on this frame; its apex is where the target was predicted."""
    gray: np.ndarray | None = None
    """Downscaled gray copy, for corners and LK (see :meth:`SearchState._gray`)."""
    points: np.ndarray | None = None
    """FAST corners inside the fan, frame coordinates (n, 2) (see :meth:`SearchState._points`)."""
    clusters: list[np.ndarray] | None = None
    next_cluster: int = 0


@dataclass(frozen=True, slots=True)
class Candidate:
    """One verified cluster: where, how good, and whether it was taken."""

    center: tuple[float, float]
    q_cand: float
    accepted: bool


@dataclass
class SearchState:
    """One loss's search: the buffer, the LK chain, and the evaluation pointer."""

    rd: ReliableDetector
    params: RecoveryParams
    theta_p: float
    loss: LossInfo
    image_size: tuple[int, int]
    k: int = 0
    buffer: list[_Buffered] = field(default_factory=list)
    fan: Fan | None = None
    tried: int = 0
    screened: int = 0
    """Candidates the appearance screen passed over without an RD call."""
    last: Candidate | None = None
    best_q_cand: float = 0.0

    def __post_init__(self) -> None:
        # k counts frames from the last good frame, which the loss was declared after.
        self.k = max(self.loss.frames_since - 1, 0)
        w = self.image_size[0]
        self.scale = min(1.0, self.params.work_width / w)
        self.corners = StrongestCorners(12)

    def add_frame(self, frame: Frame, k: int | None = None) -> None:
        """A frame since the loss (the ``k``-th from the last good frame; default: the
        one after the last added — a worker that skipped frames passes the true count,
        so the fan grows with time, not with the frames it happened to see)."""
        self.k = self.k + 1 if k is None else k
        loss = self.loss
        self.fan = fan_at(self.k, loss.box.center, loss.velocity, loss.box.diag, loss.box.area,
                          self.image_size, self.params)
        self.buffer.append(_Buffered(frame, self.fan))
        while len(self.buffer) > self.params.buffer_frames:
            self.buffer.pop(0)

    def evaluate_one(self, best_quality: float, budget: RDBudget) -> Box | None:
        """Verify the next cluster of the oldest buffered frame that passes the appearance
        screen (those that do not are passed over at the cost of a histogram), if
        ``budget`` grants the RD call; a box in the newest buffered frame when a
        candidate is accepted."""
        size = self.loss.box.size
        eps = math.sqrt(size[0] * size[1])
        screen = self.loss.worth_a_call
        while True:
            oldest = self._oldest_with_candidates(eps)
            if oldest is None:
                return None
            assert oldest.clusters is not None
            mean_x, mean_y = self._points(oldest)[oldest.clusters[oldest.next_cluster]].mean(axis=0)
            centroid = (float(mean_x), float(mean_y))
            if screen is None or screen(oldest.image, Box.from_center(*centroid, *size)):
                break
            oldest.next_cluster += 1
            self.screened += 1
        if not budget.grant(Cause.RECOVERY):
            return None
        oldest.next_cluster += 1
        det = self.rd.detect(oldest.image, centroid, size)
        q_cand = min(max(det.confidence / self.theta_p, 0.0), 1.0)
        self.tried += 1
        self.best_q_cand = max(self.best_q_cand, q_cand)
        accepted = (q_cand > best_quality and q_cand >= self.params.accept_min
                    and self._looks_right(oldest.image, det.box))
        self.last = Candidate(centroid, q_cand, accepted)
        if not accepted:
            return None
        links = lk_chain([self._gray(b) for b in self.buffer], det.box, self.scale)
        carried = carry_along(det.box.center, links, radius=math.sqrt(size[0] * size[1]))
        return det.box.with_center(*carried)


    def _oldest_with_candidates(self, eps: float) -> _Buffered | None:
        """The oldest buffered frame with clusters left to verify (frames used up leave
        the buffer); None until ``min_buffered`` frames are in."""
        while len(self.buffer) >= self.params.min_buffered:
            oldest = self.buffer[0]
            if oldest.clusters is None:
                oldest.clusters = self._candidates(oldest, eps)
            if oldest.next_cluster < len(oldest.clusters):
                return oldest
            self.buffer.pop(0)  # used up: the next oldest frame is evaluated now
        return None

    def _looks_right(self, frame: Frame, box: Box) -> bool:
        check = self.loss.looks_like_target
        return check is None or check(frame, box)

    def _candidates(self, buffered: _Buffered, eps: float) -> list[np.ndarray]:
        """The clusters worth an RD call, most probable first: those with at least
        ``min_cluster_points`` corners (one or two isolated corners are texture, not an
        object), nearest to the predicted position first (the paper leaves the order
        open; the prediction is where the target most likely is)."""
        points = self._points(buffered)
        groups = [g for g in cluster_points(points, eps) if len(g) >= self.params.min_cluster_points]
        apex_x, apex_y = buffered.fan.center

        def distance(group: np.ndarray) -> float:  # not np.linalg.norm: a vector's norm is a BLAS dot
            mean_x, mean_y = points[group].mean(axis=0)
            return math.hypot(float(mean_x) - apex_x, float(mean_y) - apex_y)

        return sorted(groups, key=distance)

    def _gray(self, buffered: _Buffered) -> np.ndarray:
        """The buffered frame's downscaled gray copy, made once."""
        if buffered.gray is None:
            buffered.gray = _small_gray(buffered.image, self.scale)
        return buffered.gray

    def _points(self, buffered: _Buffered) -> np.ndarray:
        """The buffered frame's strongest corners inside its fan, found once."""
        if buffered.points is None:
            corners = _strongest_corners(self.corners, self._gray(buffered), buffered.fan, self.scale,
                                         self.params.m_rec)
            buffered.points = corners / self.scale
        return buffered.points


def _surer_than_the_track(q_cand: float, record: FrameRecord) -> bool:
    """Whether a place found, refined on this frame to ``q_cand``, may take the track from
    the loop's own box: where the loop's RD decided this frame, only if the RD is surer
    of the place (``Q_cand`` against its own ``clip(c_det/θ_p, 0, 1)``, the same formula
    on the same frame). The loss's best ``Q_inst``, which a candidate already had to
    beat, also carries the colour and retention factors that a candidate's score does
    not, so a candidate the RD was less sure of than of the box it had been following
    all along could win, and the track jumped off its target."""
    if record.detector != Choice.RD or record.held:
        return True
    return q_cand > record.c_term


_FAST_MARGIN = 4
"""Pixels around the fan that FAST must see to score its corners as on the whole image:
the radius-3 circle of the test plus the neighbours of non-maximum suppression."""


def _strongest_corners(corners: StrongestCorners, gray: np.ndarray, fan: Fan, scale: float,
                       limit: int) -> np.ndarray:
    """The ``limit`` strongest FAST corners of ``gray`` inside ``fan`` (coordinates of
    ``gray``, strongest first, ties in scan order), shape (n, 2).

    OpenCV's FAST scores the whole image and only then drops the corners outside its
    mask, so the detector is run on the fan's bounding square (and the margin FAST
    needs) instead: the same corners at a fraction of the cost while the fan is small."""
    rows, cols = gray.shape
    x0, y0, x1, y1 = 0, 0, cols, rows
    if not fan.whole_image:
        reach = max(fan.radius, fan.apex_radius) * scale + 1 + _FAST_MARGIN
        cx, cy = fan.center[0] * scale, fan.center[1] * scale
        x0, x1 = max(0, math.floor(cx - reach)), min(cols, math.ceil(cx + reach) + 1)
        y0, y1 = max(0, math.floor(cy - reach)), min(rows, math.ceil(cy + reach) + 1)
    if x1 - x0 < 1 or y1 - y0 < 1:
        return np.empty((0, 2), np.float32)
    mask = fan_mask(fan, gray.shape, scale)[y0:y1, x0:x1]
    points = corners.find(np.ascontiguousarray(gray[y0:y1, x0:x1]), np.ascontiguousarray(mask), limit)
    return points + np.array([x0, y0], np.float32)


def _small_gray(frame: Frame, scale: float) -> np.ndarray:
    gray = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    if scale < 1.0:
        gray = cv2.resize(gray, (int(round(gray.shape[1] * scale)), int(round(gray.shape[0] * scale))),
                          interpolation=cv2.INTER_AREA)
    return gray


def lk_chain(grays: list[np.ndarray], box: Box, scale: float) -> list[Link]:
    """The LK links that carry ``box`` (in the first of ``grays``) through every later
    buffered frame: corners in and around the box, followed frame to frame; where too
    few survive, a fresh grid around the carried position takes over. Built for the one
    accepted candidate only, so the search does no LK work on frames it never carries
    anything through."""
    links: list[Link] = []
    position = box.center
    pts = _seed_points(grays[0], box, scale)
    for prev, cur in itertools.pairwise(grays):
        if len(pts) < 3:
            pts = _seed_points(prev, box.with_center(*position), scale)
        p1, status, _ = cv2.calcOpticalFlowPyrLK(prev, cur, (pts * scale).astype(np.float32).reshape(-1, 1, 2),
                                                None, winSize=(15, 15), maxLevel=3)
        ok = status.ravel() == 1
        link = Link(pts[ok], p1.reshape(-1, 2)[ok] / scale)
        links.append(link)
        position = carry(position, link, radius=math.sqrt(box.w * box.h))
        pts = link.dst
    return links


def _seed_points(gray: np.ndarray, box: Box, scale: float) -> np.ndarray:
    """Up to 30 good corners in the box grown by half, else a 5×5 grid over the box;
    frame coordinates."""
    h, w = gray.shape
    region = box.with_size(box.w * 1.5, box.h * 1.5)
    x1, y1, x2, y2 = (int(round(v * scale)) for v in region.xyxy())
    x1, y1, x2, y2 = max(x1, 0), max(y1, 0), min(x2, w), min(y2, h)
    if x2 - x1 >= 8 and y2 - y1 >= 8:
        found = cv2.goodFeaturesToTrack(gray[y1:y2, x1:x2], 30, 0.01, 3)
        if found is not None and len(found) >= 5:
            return found.reshape(-1, 2) / scale + np.array([x1, y1]) / scale
    gx, gy = np.meshgrid(np.linspace(box.x, box.x + box.w, 5), np.linspace(box.y, box.y + box.h, 5))
    return np.stack([gx.ravel(), gy.ravel()], axis=1).astype(np.float32)


class DistractedSearch:
    """The :class:`hclt_cli.loop.tracker.Recovery` of HCLT.

    With a ``sweep``, each frame's work also searches one tile of the global sweep
    (:mod:`hclt_cli.loop.sweep`) when the fan gave no candidate, so that the sweep goes on
    while LOST without costing the loop an RD call. It is the search's own sweep: its
    round is not the loop's, and the two never touch the same state from two threads."""

    def __init__(self, rd: ReliableDetector, params: RecoveryParams, theta_p: float,
                 sweep: GlobalSweep | None = None) -> None:
        self.rd, self.params, self.theta_p = rd, params, theta_p
        self.sweep = sweep
        self._tile: SweepResult | None = None
        self.failures = 0
        self.last_error: str | None = None
        self._state: SearchState | None = None
        self._best_quality = 0.0
        self._generation = 0
        self._found: queue.Queue[tuple[int, Box]] = queue.Queue()
        self._unproven: tuple[int, Box] | None = None
        """A found place whose proof on the current frame the budget has not granted yet."""
        self._inbox: queue.Queue[_Work | None] = queue.Queue(maxsize=1)
        self._k = 0
        """Frames handed over since the last good frame of the current loss."""
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    # -- Recovery protocol ---------------------------------------------------------------

    def start(self, frame: Frame, loss: LossInfo) -> None:
        with self._lock:
            self._generation += 1
            h, w = frame.shape[:2]
            self._state = SearchState(self.rd, self.params, self.theta_p, loss, (w, h))
            self._best_quality = loss.best_quality
            self._k = max(loss.frames_since - 1, 0)
            self._tile = None
            if self.sweep is not None:
                self.sweep.reset(loss.template_size or loss.box.size)
        if self.params.worker == "thread" and self._thread is None:
            self._thread = threading.Thread(target=self._work, name="hclt-recovery", daemon=True)
            self._thread.start()

    def step(self, frame: Frame, record: FrameRecord, budget: RDBudget) -> Box | None:
        """Hand over this LOST frame; a recovered box for it, if the search found one
        (then ``record.q_cand`` is that box's ``Q_cand`` on this frame). Every RD call of
        the search is asked of ``budget``."""
        if self._state is None:
            return None
        if not math.isnan(record.q_inst):
            self._best_quality = max(self._best_quality, record.q_inst)
        self._k += 1
        # A copy: the search keeps the frame (its buffer, the worker's inbox) after the step,
        # and a caller may reuse one buffer for every frame.
        work = _Work(self._generation, frame.copy(), self._best_quality, self._k, record.box, record.score, budget)
        if self.params.worker == "inline":
            self._search(work)
        else:
            self._offer(work)
        self._fill(record)
        found = self._take_found()
        if found is None:
            return None
        refined = self._refine(frame, found, budget)
        if refined is None or not _surer_than_the_track(refined[1], record):
            return None
        box, record.q_cand = refined
        return box

    def stop(self) -> None:
        with self._lock:
            self._generation += 1
            self._state = None
            self._unproven = None

    def close(self) -> None:
        """End the worker thread (idempotent)."""
        self.stop()
        if self._thread is not None:
            self._offer(None)
            self._thread.join(timeout=5)
            self._thread = None

    # -- internals --------------------------------------------------------------------

    def _offer(self, item: _Work | None) -> None:
        """Put the newest frame in the one-slot inbox, dropping an unprocessed older one:
        the loop must never wait for the search."""
        while True:
            try:
                self._inbox.put_nowait(item)
                return
            except queue.Full:
                try:
                    self._inbox.get_nowait()
                except queue.Empty:
                    pass

    def _work(self) -> None:
        while True:
            item = self._inbox.get()
            if item is None:
                return
            self._search(item)

    def _search(self, work: _Work) -> None:
        generation = work.generation
        with self._lock:
            state = self._state if generation == self._generation else None
        if state is None:
            return
        self._tile = None  # this frame's tile, if it gets one: the log shows no older one
        try:
            state.add_frame(work.frame, work.k)
            found = state.evaluate_one(work.best_quality, work.budget)
            if (found is None and self.sweep is not None
                    and self.sweep.due(work.k, state.loss.search_shrunk(work.box))):
                self._tile = self.sweep.step(work.frame, work.box, work.confidence, state.loss.looks_like_target,
                                             work.budget)
                found = None if self._tile is None else self._tile.found
        except Exception as err:  # noqa: BLE001 - the search must never take the loop down
            self.failures += 1
            self.last_error = f"{type(err).__name__}: {err}"
            with self._lock:
                if generation == self._generation:
                    self._state = SearchState(self.rd, self.params, self.theta_p, state.loss, state.image_size)
            return
        if found is not None:
            self._found.put((generation, found))

    def _take_found(self) -> Box | None:
        """The place found that waits for its proof, else the newest found, of the current
        loss."""
        if self._unproven is not None:
            generation, box = self._unproven
            self._unproven = None
            if generation == self._generation:
                return box
        while True:
            try:
                generation, box = self._found.get_nowait()
            except queue.Empty:
                return None
            if generation == self._generation:
                return box

    def _refine(self, frame: Frame, box: Box, budget: RDBudget) -> tuple[Box, float] | None:
        """An RD detection on the current frame at the carried position: the search's
        newest buffered frame may be a frame or two behind the loop, and the LK chain
        may have drifted a little, so a miss is tried once more with a search region half
        as large again (the widest the Siamese RDs still localise well at). The box must
        pass the loss's appearance proof again, on this frame. Each detection is a
        hand-over's proof, asked of ``budget``; a place whose first proof it refuses waits
        for the next frame."""
        state = self._state
        check = None if state is None else state.loss.looks_like_target
        try:
            for scale in (1.0, 1.5):
                if not budget.grant(Cause.HANDOVER):
                    if scale == 1.0:
                        self._unproven = (self._generation, box)
                    return None
                det = self.rd.detect(frame, box.center, box.size, search_scale=scale)
                q_cand = min(max(det.confidence / self.theta_p, 0.0), 1.0)
                if q_cand >= self.params.accept_min and (check is None or check(frame, det.box)):
                    return det.box, q_cand
        except Exception as err:  # noqa: BLE001 - as in the worker: never take the loop down
            self.failures += 1
            self.last_error = f"{type(err).__name__}: {err}"
        return None

    def _fill(self, record: FrameRecord) -> None:
        state = self._state
        if state is None:
            return
        fan = state.fan
        if fan is not None:
            record.fan_cx, record.fan_cy = fan.center
            record.fan_theta, record.fan_half_angle, record.fan_radius = fan.theta, fan.half_angle, fan.radius
            record.fan_whole_image = fan.whole_image
        tile = self._tile
        if tile is not None:
            record.sweep_active, (record.sweep_cx, record.sweep_cy) = True, tile.center
            record.sweep_side, record.sweep_score = tile.side, tile.score
        record.candidates_tried = state.tried
        record.best_q_cand = state.best_q_cand
        if state.last is not None:
            record.cand_x, record.cand_y = state.last.center
            record.q_cand = state.last.q_cand
        record.recovery_failures = self.failures
