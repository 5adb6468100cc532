"""The RD budget: how many RD calls the hybrid may make, and who gets them first.

Every RD call costs the same network run whatever asked for it, and the hybrid's speed
is set by how many it makes: the switch's schedule, the quality gate, an FD that doubts
its own detection, the drift guard, the loop's own search while LOST, a recovery
candidate, a sweep tile, the proof of a hand-over. Counted by frames ("the RD ran on
this frame") the extra calls of recovery and hand-overs disappear; so every call is
counted here, by its :class:`Cause`, and every call is paid from one budget.

The budget is a token bucket: ``per_frame`` calls of credit accrue with every frame, up
to what ``window`` frames accrue (so a stretch that needed no RD saves for a later burst,
but not without bound), and each call spends one. Over any ``n`` consecutive frames the
RD therefore runs at most ``per_frame · (n + window)`` times, and on average never more
than ``per_frame`` times a frame. Credit is granted by priority: a call of a lower
:data:`TIER` must leave the credit that the tiers above it are guaranteed
(:data:`RESERVE`), so the schedule never spends what a loss or a doubt would need, and
calls at the steady rate are spread evenly (each waits for its credit) instead of coming
in bursts. A loss, too, leaves the bucket's last two calls: a long absence would
otherwise spend all of it on a target that is not there, and the frames right after its
return — the FD's template then the oldest it gets, its doubts the likeliest — would
find none. Among the searches of a long loss, the first to ask is granted first, until
the loop says its own search has lost its footing: then they share the calls
(:data:`SEARCH_SHARE`).

The order — a loss and its recovery first, then the gate and the FD's doubts, then the
schedule — is the order of what a missing call costs: a loss left unsearched is a target
not re-found, a doubt left unchecked is the FD's own guess kept for one frame (the drift
guard's prediction, as in the paper), a schedule call postponed is an FD run one frame
longer.

Plain arithmetic and counts, no knowledge of detectors or time, and deterministic: on
the same frames the same calls are granted, on any machine and load. The distracted
search may ask from its worker thread, so grants are made under a lock.
"""

from __future__ import annotations

import math
import threading
from collections import Counter
from enum import Enum


class Cause(str, Enum):
    """Why the RD was called."""

    SCHEDULE = "schedule"
    """The switch's schedule (economy, speed rule, fixed share, the longest FD run, a mode)."""
    GATE = "gate"
    """The quality gate: ``Q_t`` fell below ``τ_low``."""
    DOUBT = "doubt"
    """The FD's detection was not confident enough (``fd_fallback_score``)."""
    DRIFT = "drift"
    """The FD's box strayed from the prediction (the drift guard)."""
    LOST = "lost"
    """The loop's own search while the target is LOST."""
    RECOVERY = "recovery"
    """A distracted-search candidate verified."""
    SWEEP = "sweep"
    """A tile of the global sweep."""
    HANDOVER = "handover"
    """The re-detection that proves a hand-over on the current frame."""


TIER = {Cause.HANDOVER: 0, Cause.LOST: 0, Cause.RECOVERY: 0, Cause.SWEEP: 0,
        Cause.GATE: 1, Cause.DOUBT: 1, Cause.DRIFT: 1,
        Cause.SCHEDULE: 2}
"""Priority of each cause: 0 (a loss and its recovery) before 1 (the gate and the FD's
doubts) before 2 (the schedule)."""

RESERVE = (2.0, 1.0, 2.0)
"""Credit each tier must leave after its call: a loss keeps two calls for the frames after
the target's return, the doubts keep one for a loss, the schedule two, one of them for a
doubt. So the order holds while the bucket has credit, and at its bottom a loss paces
itself at the budget's rate while a track that has just come back may still check a
doubt. Capped by the bucket's depth, so a small budget still grants every tier
something. The proof of a hand-over leaves nothing: it is the target's return that the
loss's reserve is kept for, and it follows the search call that found the place, which
at the bucket's bottom has just spent the credit above the reserve (made to wait, the
place was searched again on the search's next call, and refused its proof again)."""


SEARCH_SHARE = {Cause.LOST: 0.5, Cause.RECOVERY: 0.25, Cause.SWEEP: 0.25}
"""The three searches for a lost target and their shares of the calls, once the loop
says they share (:meth:`RDBudget.share_searches`): the loop's own search at the last box
half of them, the distracted search's candidates and the global sweep a quarter each.
They ask in that order within a frame, so at the bucket's bottom, first come, first
served, the loop's own search takes every call of a long loss. That is right while the
target may still be at the last box (an occlusion, a hard stretch the RD still half
follows), and wrong once that search has lost its footing: its box shrunk onto the
background, it looks at a patch a fraction of the target's size, and a target that comes
back beside it is never seen."""


class RDBudget:
    """A token bucket of RD calls with priorities; ``per_frame`` None means unbounded
    (every call is granted, and still counted)."""

    def __init__(self, per_frame: float | None, window: int) -> None:
        self.window = window
        self.per_frame = per_frame
        self.credit = self._depth()
        self._calls: Counter[Cause] = Counter()
        self._denied = 0
        self._turns = _Turns()
        self._sharing: dict[int, bool] = {}
        self._lock = threading.Lock()

    def reset(self) -> None:
        """A new track (init): full credit, since a new track needs the RD most (its FD has
        proven nothing yet, and a hard start — a small target, a distractor beside it —
        cannot wait for credit to accrue)."""
        with self._lock:
            self.credit = self._depth()
            self._calls = Counter()
            self._denied = 0
            self._turns = _Turns()
            self._sharing = {}

    def next_frame(self, per_frame: float | None) -> None:
        """A new frame: credit accrues at ``per_frame`` (the rate may change from frame to
        frame, as when it follows the measured step times)."""
        with self._lock:
            self.per_frame = per_frame
            depth = self._depth()
            self.credit = depth if math.isinf(depth) else min(depth, self.credit + self._rate())
            self._turns.frame += 1

    def take_counts(self) -> tuple[Counter[Cause], int]:
        """The calls granted, by cause, and the calls refused since the last time this was
        asked (the loop asks once per frame; a search thread's calls land in the frame
        they were made in)."""
        with self._lock:
            calls, denied = self._calls, self._denied
            self._calls, self._denied = Counter(), 0
            return calls, denied

    @property
    def bounded(self) -> bool:
        return self.per_frame is not None

    def schedule_rate(self) -> float | None:
        """The rate one tracker's schedule may plan its own calls on: the budget's (None:
        unbounded); a share of it where several trackers draw on one budget."""
        return self.per_frame

    def share_searches(self, on: bool, tracker: int = 0) -> None:
        """Whether the searches for a lost target share the calls by :data:`SEARCH_SHARE`
        from now on (else the first to ask is granted first, the default); each loop
        drawing on the budget says so for its own searches on every frame (``tracker``:
        which one), and they share while any says so."""
        with self._lock:
            self._sharing[tracker] = on
            self._turns.share(any(self._sharing.values()))

    def allows(self, cause: Cause) -> bool:
        """Whether a call for ``cause`` would be granted now (nothing is spent)."""
        with self._lock:
            return self._allows(cause)

    def grant(self, cause: Cause) -> bool:
        """Ask for one call: spends a call of credit and counts it when granted."""
        with self._lock:
            if not self._allows(cause):
                self._denied += 1
                self._turns.refused(cause)
                return False
            self.credit -= 1.0
            self._calls[cause] += 1
            self._turns.granted(cause)
            return True

    def grants_all(self, calls: int) -> bool:
        """Whether the next ``calls`` calls would all be granted, whatever their causes and
        order (nothing is spent): who asks first cannot change a grant."""
        with self._lock:
            if self.per_frame is None:
                return True
            reserve = min(max(RESERVE), max(self._depth() - 1.0, 0.0))
            return self.credit >= calls + reserve - 1e-9

    def _allows(self, cause: Cause) -> bool:
        if self.per_frame is None:
            return True
        depth = self._depth()
        reserve = 0.0 if cause is Cause.HANDOVER else min(RESERVE[TIER[cause]], max(depth - 1.0, 0.0))
        return self.credit >= 1.0 + reserve + self._turns.ahead(cause) - 1e-9

    def _rate(self) -> float:
        return math.inf if self.per_frame is None else self.per_frame

    def _depth(self) -> float:
        """The most credit the bucket holds: ``window`` frames of it, and at least one
        call, so any budget above zero can grant a call."""
        if self.per_frame is None:
            return math.inf
        return max(self.per_frame * self.window, 1.0)


class _Turns:
    """Whose turn it is among the searches of :data:`SEARCH_SHARE` while they share: each
    call granted to a search is owed to the searches asking (refused on this frame or the
    one before) in proportion to their shares, and a search leaves a call of credit for
    each one that is owed more than it (of two owed as much, the one that waited longer
    goes first). A search that stopped asking (the distracted search with nothing left to
    verify, the sweep between rounds) holds no one up and is owed nothing, and while the
    bucket has credit for all of them, no one waits. Sharing starts afresh each time it
    is turned on."""

    def __init__(self) -> None:
        self.frame = 0
        self.sharing = False
        self._owed: dict[Cause, float] = {}
        self._asking: dict[Cause, int] = {}
        """The frame each search was last refused on, while it has not been granted since."""
        self._granted = 0
        self._last: dict[Cause, int] = {}
        """How many search calls had been granted before each search's last one: of two
        searches owed as much, the one that waited longer goes first."""

    def ahead(self, cause: Cause) -> int:
        """The searches whose turn comes before ``cause``'s (0 for any other cause, and
        while the searches do not share)."""
        if cause not in SEARCH_SHARE or not self.sharing:
            return 0
        return sum(1 for other in self._others_asking(cause) if self._rank(other) > self._rank(cause))

    def _rank(self, cause: Cause) -> tuple[float, int]:
        return round(self._owed.get(cause, 0.0), 9), -self._last.get(cause, -1)

    def refused(self, cause: Cause) -> None:
        if cause in SEARCH_SHARE:
            self._asking[cause] = self.frame

    def share(self, on: bool) -> None:
        if on != self.sharing:
            self.sharing, self._owed, self._last = on, {}, {}

    def granted(self, cause: Cause) -> None:
        if cause not in SEARCH_SHARE:
            return
        self._asking.pop(cause, None)
        if not self.sharing:
            return
        sharing = [cause, *self._others_asking(cause)]
        total = sum(SEARCH_SHARE[c] for c in sharing)
        self._owed = {c: self._owed.get(c, 0.0) + SEARCH_SHARE[c] / total for c in sharing}
        self._owed[cause] -= 1.0
        self._last[cause] = self._granted
        self._granted += 1

    def _others_asking(self, cause: Cause) -> list[Cause]:
        return [c for c, frame in self._asking.items() if c is not cause and frame >= self.frame - 1]
