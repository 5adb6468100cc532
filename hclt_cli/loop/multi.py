"""Several targets in one video on one RD budget.

One :class:`~hclt_cli.loop.tracker.HCLTracker` per target (each its own observer,
switch, quality score, FD and recovery; the RD's networks shared, see
:mod:`hclt_cli.detectors.sharing`), and one RD budget for all of them: a frame's RD
calls, counted across every target, are paid from one token bucket that accrues once per
frame. A wrapper that ran one whole tracker per target would make the RD cost grow with
every target; here the budget caps what the frame costs, and its priorities decide which
target gets the RD: a call for a LOST target before a doubt of another target's FD (while
the bucket holds more than the two calls a loss leaves for a target that has just come
back), before any schedule call (the reserve of :mod:`hclt_cli.loop.budget` holds across
targets, since they draw on one bucket).

Within a frame the targets step in order of need — LOST ones first, then by rising
``Q_t`` — so where credit is short the target that needs the RD most asks first. The
order is a function of the previous frame's states only: the same frames give the same
grants on any machine.

Where the bucket holds credit for every call all targets could ask for in the frame
(:data:`MAX_GRANTS_PER_STEP` each), no order can change a grant, and with ``threads``
above one the targets step at once, each on a core of its own (onnxruntime and OpenCV
release the GIL while they work), which is where the second target's RD call stops
costing a whole call of time. On the modelled clock and with the searches inline (as
evaluations and file runs run them), the records are those of the targets stepping one after the
other in order of need — the credit each record shows is put back to what it would have
read then — so the threads change the time a frame takes, never a box or a grant. On
the measured clock (live input) the step times the schedules read are the threads',
and a search on its worker asks whenever it is ready, so there the threads move the
schedule as the machine's load does. Where credit is short the targets step one after
the other, in that order.

On a frame where a target ahead in the order runs the RD, a target whose FD did not
doubt itself takes its schedule's next re-anchoring there if it is half due or more
(:mod:`hclt_cli.loop.detection`, :class:`FramePeers`), so that the targets' RD calls
fall on the same frames, where, stepping at once, they run side by side, each on a core
of its own. A re-anchoring moves by at most half its interval: by the schedule's credit
the calls stay as many (the early call spends the credit the schedule's own would have);
by the longest FD run a target beside one whose RD runs often re-anchors at most twice
as often as alone, every such call paid from the bucket at the schedule's priority. A
target asks only about those ahead of it, so the answer is the same whether the targets
step at once or one after the other.

The bucket's rate is ``switching.rd_budget`` RD calls per frame across all targets, or
what ``f_target`` allows for the whole frame, whichever is lower: a frame of ``n``
targets costs the sum of their steps, so with each target's step times ``t_RD`` (one RD
call) and ``t_FD`` (none) the frame meets ``τ`` with ``k`` RD calls when
``k ≤ (τ − Σ t_FD) / mean(t_RD − t_FD)``; for one target this is the switch's own rate
(:meth:`~hclt_cli.loop.switching.Switch.budget_rate`), so a group of one tracks exactly
as a lone tracker.
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import dataclass, replace

from hclt_cli.detectors.base import Frame
from hclt_cli.geometry import Box
from hclt_cli.loop.budget import Cause, RDBudget
from hclt_cli.loop.quality import TrackState
from hclt_cli.loop.record import FrameRecord
from hclt_cli.loop.rivals import Rival
from hclt_cli.loop.targets import FrameTargets
from hclt_cli.loop.tracker import HCLTracker
from hclt_cli.params import SwitchingParams

MAX_GRANTS_PER_STEP = 6
"""The most RD calls one target's step can be granted with its search inline: one for
the detector (the switch's, or the loop's own detection: a loss, a stray box, a doubt;
never both), a distracted-search candidate, a sweep tile and the proof of its
hand-over, and the hand-over proofs at the two scales of a candidate's refinement. The
bound is tight: a new RD call in the step must raise it."""


class TargetBudget(RDBudget):
    """One target's account at a budget several targets share: every call is granted (or
    refused) by the shared bucket, and counted here too, so each target's records show
    its own calls. The bucket belongs to the group: a new frame and a reset are the
    group's to make, so this account's :meth:`next_frame` changes nothing and its
    :meth:`reset` clears only its counts."""

    def __init__(self, shared: RDBudget, targets: int = 1) -> None:
        self.shared = shared
        self.targets = targets
        """How many accounts share the bucket: each target's schedule plans on its share."""
        super().__init__(None, shared.window)
        self._own: Counter[Cause] = Counter()
        self._own_denied = 0
        self._count_lock = threading.Lock()

    @property
    def credit(self) -> float:
        """The shared bucket's credit."""
        return self.shared.credit

    @credit.setter
    def credit(self, value: float) -> None:
        """The base class sets its own credit; an account has none."""

    @property
    def per_frame(self) -> float | None:
        """The shared bucket's rate (RD calls per frame, all targets)."""
        return self.shared.per_frame

    @per_frame.setter
    def per_frame(self, value: float | None) -> None:
        """The base class sets its own rate; an account has none."""

    @property
    def bounded(self) -> bool:
        return self.shared.bounded

    def schedule_rate(self) -> float | None:
        rate = self.shared.per_frame
        return None if rate is None else rate / self.targets

    def reset(self) -> None:
        with self._count_lock:
            self._own, self._own_denied = Counter(), 0

    def next_frame(self, per_frame: float | None) -> None:
        """The group advances the shared bucket once per frame, for every target."""

    def share_searches(self, on: bool, tracker: int = 0) -> None:
        """Said for this target's searches, to the shared bucket: the account itself is
        the tracker it speaks for, whatever ``tracker`` says."""
        self.shared.share_searches(on, tracker=id(self))

    def allows(self, cause: Cause) -> bool:
        return self.shared.allows(cause)

    def grant(self, cause: Cause) -> bool:
        granted = self.shared.grant(cause)
        with self._count_lock:
            if granted:
                self._own[cause] += 1
            else:
                self._own_denied += 1
        return granted

    def take_counts(self) -> tuple[Counter[Cause], int]:
        with self._count_lock:
            calls, denied = self._own, self._own_denied
            self._own, self._own_denied = Counter(), 0
            return calls, denied


def shared_rate(params: SwitchingParams, times: Sequence[tuple[float | None, float | None]]) -> float | None:
    """The shared bucket's rate for the next frame, in RD calls across all targets:
    ``rd_budget`` (0: none) or what ``f_target`` allows for the whole frame, whichever is
    lower; None (unbounded) in the ablation modes. ``times`` holds each target's step
    times ``(t_RD, t_FD)`` in seconds (None until known)."""
    if params.mode != "hybrid":
        return None
    rates = [r for r in (params.rd_budget or None, _implied(params, times)) if r is not None]
    return min(rates) if rates else None


def _implied(params: SwitchingParams, times: Sequence[tuple[float | None, float | None]]) -> float | None:
    """``(τ − Σ t_FD) / mean(t_RD − t_FD)``, at least one call per target every
    ``max_fd_run + 1`` frames; None before every time is known or when the RD costs no
    more than the FD."""
    known = [(rd, fd) for rd, fd in times if rd is not None and fd is not None]
    if not known or len(known) < len(times) or any(rd <= fd for rd, fd in known):
        return None
    n = len(known)
    floor = n / (params.max_fd_run + 1)
    spare = 1.0 / params.f_target - sum(fd for _, fd in known)
    return max(floor, spare / (sum(rd - fd for rd, fd in known) / n))


class FramePeers:
    """What each target's detection said about the RD on the current frame, for the
    targets that step after it (:class:`~hclt_cli.loop.detection.Peers`): a target asks
    only about those before it in the frame's order, so where they step at once it waits
    on nothing that waits on it, and where they step one after the other the answers are
    already there — the same answers either way."""

    def __init__(self, targets: int) -> None:
        self._said = [threading.Event() for _ in range(targets)]
        self._runs_rd = [False] * targets
        self._ahead: list[list[int]] = [[] for _ in range(targets)]

    def start(self, order: Sequence[int]) -> None:
        """A new frame, its targets stepping in ``order`` (no target is stepping)."""
        for rank, i in enumerate(order):
            self._ahead[i] = list(order[:rank])
            self._runs_rd[i] = False
            self._said[i].clear()

    def announce(self, target: int, runs_rd: bool) -> None:
        """``target``'s detection runs the RD (or not); only its first word on a frame counts."""
        if not self._said[target].is_set():
            self._runs_rd[target] = runs_rd
            self._said[target].set()

    def ahead_run_rd(self, target: int) -> bool:
        """Whether a target ahead of ``target`` on this frame runs the RD, once each has said."""
        ahead = self._ahead[target]
        for i in ahead:
            self._said[i].wait()
        return any(self._runs_rd[i] for i in ahead)

    def of(self, target: int) -> TargetPeers:
        """``target``'s side of the frame, for its detection stage."""
        return TargetPeers(self, target)


@dataclass(frozen=True, slots=True)
class TargetPeers:
    """One target's view of its :class:`FramePeers`."""

    frame: FramePeers
    target: int

    def announce(self, runs_rd: bool) -> None:
        self.frame.announce(self.target, runs_rd)

    def ahead_run_rd(self) -> bool:
        return self.frame.ahead_run_rd(self.target)


class MultiTargetLoop:
    """The closed loop over several targets: ``init`` with one box per target, then
    ``step`` every frame (a pipeline stepper, as a lone tracker is).

    ``trackers`` must each hold a :class:`TargetBudget` of ``budget`` (the builder makes
    them so); their RDs may share networks (:func:`~hclt_cli.detectors.sharing.twin`).
    """

    def __init__(self, trackers: Sequence[HCLTracker], budget: RDBudget, threads: int = 1) -> None:
        if not trackers:
            raise ValueError("a multi-target loop needs at least one tracker")
        for tracker in trackers:
            if not isinstance(tracker.budget, TargetBudget) or tracker.budget.shared is not budget:
                raise ValueError("every tracker of the group must hold an account at the group's budget")
        self.trackers = tuple(trackers)
        self.budget = budget
        self.params = trackers[0].params
        self.clock = trackers[0].clock
        """The first target's scheduling clock (every target's is of the same kind), for reports."""
        self.threads = max(1, min(threads, len(self.trackers)))
        """Targets stepped at once where the credit allows it (the caller's thread is one)."""
        self.peers = FramePeers(len(self.trackers))
        if len(self.trackers) > 1:
            for i, tracker in enumerate(self.trackers):
                tracker.detection.peers = self.peers.of(i)
        self._pool: ThreadPoolExecutor | None = None
        self.frames_together = 0
        """Frames whose targets stepped at once (the rest stepped one after the other)."""

    def __len__(self) -> int:
        return len(self.trackers)

    def init(self, frame: Frame, boxes: Sequence[Box], frame_index: int = 0,
             timestamp: float = math.nan) -> FrameTargets:
        """Start every target on its box in ``frame`` (one box per tracker, in order)."""
        if len(boxes) != len(self.trackers):
            raise ValueError(f"{len(boxes)} boxes for {len(self.trackers)} targets")
        t0 = time.perf_counter()
        self.budget.reset()
        records = tuple(t.init(frame, box, frame_index, timestamp) for t, box in zip(self.trackers, boxes, strict=True))
        return FrameTargets(records, (time.perf_counter() - t0) * 1000.0)

    def step(self, frame: Frame, frame_index: int | None = None, timestamp: float = math.nan) -> FrameTargets:
        """Track every target in one frame: the shared bucket accrues once, then the
        targets step in order of need, each granted its RD calls by the bucket."""
        t0 = time.perf_counter()
        self.budget.next_frame(shared_rate(self.params.switching, [(t.switch.t_rd, t.switch.t_fd)
                                                                   for t in self.trackers]))
        order = self.order()
        self.peers.start(order)
        self._show_rivals()
        if self.threads > 1 and self.budget.grants_all(len(order) * MAX_GRANTS_PER_STEP):
            records = self._step_together(order, frame, frame_index, timestamp)
            self.frames_together += 1
        else:
            stepped = {i: self._step_one(i, frame, frame_index, timestamp) for i in order}
            records = [stepped[i] for i in range(len(self.trackers))]
        self.budget.take_counts()  # the accounts hold the counts; the bucket's own would only grow
        return FrameTargets(tuple(records), (time.perf_counter() - t0) * 1000.0)

    def _show_rivals(self) -> None:
        """Each target's rivals on this frame: the others' boxes as the last frame left
        them (so the targets' order and threads change nothing) and their first histograms."""
        if len(self.trackers) < 2:
            return
        for i, tracker in enumerate(self.trackers):
            tracker.rivals.see(Rival(j, t.box, t.histogram.template) for j, t in enumerate(self.trackers)
                               if j != i and t.box is not None)

    def _step_together(self, order: list[int], frame: Frame, frame_index: int | None,
                       timestamp: float) -> list[FrameRecord]:
        """Every target's step at once, the first in ``order`` on this thread; each
        record's credit is then the credit before the frame less the calls of the targets
        up to it in ``order``, as stepping one after the other would have left it."""
        credit = self.budget.credit
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.threads - 1, thread_name_prefix="hclt-target")
        first, *rest = order
        futures = {i: self._pool.submit(self._step_one, i, frame, frame_index, timestamp) for i in rest}
        try:
            stepped = {first: self._step_one(first, frame, frame_index, timestamp)}
        finally:
            wait(futures.values())  # no target is still stepping when an error leaves here
        stepped.update({i: future.result() for i, future in futures.items()})
        spent = 0
        for i in order:
            spent += stepped[i].rd_calls
            if math.isfinite(stepped[i].rd_credit):
                stepped[i] = replace(stepped[i], rd_credit=credit - spent)
        return [stepped[i] for i in range(len(self.trackers))]

    def _step_one(self, i: int, frame: Frame, frame_index: int | None, timestamp: float) -> FrameRecord:
        """Target ``i``'s step; one that fails before its detection has spoken says it runs
        no RD, so that no target waits on it."""
        try:
            return self.trackers[i].step(frame, frame_index, timestamp)
        finally:
            self.peers.announce(i, False)

    def order(self) -> list[int]:
        """The targets' indices in the order they step on the next frame: LOST first, then
        by rising ``Q_t``, ties in target order."""
        def need(i: int) -> tuple[bool, float, int]:
            tracker = self.trackers[i]
            q_t = tracker.quality.q_t
            return tracker.hysteresis.state is not TrackState.LOST, q_t if math.isfinite(q_t) else 0.0, i

        return sorted(range(len(self.trackers)), key=need)

    def close(self) -> None:
        """Stop every target's recovery worker and the stepping threads (idempotent)."""
        for tracker in self.trackers:
            tracker.close()
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
