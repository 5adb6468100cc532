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
find none.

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


class RDBudget:
    """A token bucket of RD calls with priorities; ``per_frame`` None means unbounded
    (every call is granted, and still counted)."""

    def __init__(self, per_frame: float | None, window: int) -> None:
        self.window = window
        self.per_frame = per_frame
        self.credit = self._depth()
        self._calls: Counter[Cause] = Counter()
        self._denied = 0
        self._lock = threading.Lock()

    def reset(self) -> None:
        """A new track (init): full credit, since a new track needs the RD most (its FD has
        proven nothing yet, and a hard start — a small target, a distractor beside it —
        cannot wait for credit to accrue)."""
        with self._lock:
            self.credit = self._depth()
            self._calls = Counter()
            self._denied = 0

    def next_frame(self, per_frame: float | None) -> None:
        """A new frame: credit accrues at ``per_frame`` (the rate may change from frame to
        frame, as when it follows the measured step times)."""
        with self._lock:
            self.per_frame = per_frame
            depth = self._depth()
            self.credit = depth if math.isinf(depth) else min(depth, self.credit + self._rate())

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

    def allows(self, cause: Cause) -> bool:
        """Whether a call for ``cause`` would be granted now (nothing is spent)."""
        with self._lock:
            return self._allows(cause)

    def grant(self, cause: Cause) -> bool:
        """Ask for one call: spends a call of credit and counts it when granted."""
        with self._lock:
            if not self._allows(cause):
                self._denied += 1
                return False
            self.credit -= 1.0
            self._calls[cause] += 1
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
        return self.credit >= 1.0 + reserve - 1e-9

    def _rate(self) -> float:
        return math.inf if self.per_frame is None else self.per_frame

    def _depth(self) -> float:
        """The most credit the bucket holds: ``window`` frames of it, and at least one
        call, so any budget above zero can grant a call."""
        if self.per_frame is None:
            return math.inf
        return max(self.per_frame * self.window, 1.0)
