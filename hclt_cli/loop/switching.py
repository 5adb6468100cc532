"""The switching module S: which detector runs on this frame (paper §3.1, Stage 2).

Two rules, combined as in the paper:

1. **Speed-aware interleaving.** With EMA step times ``t_RD``, ``t_FD`` and the target
   frame interval ``τ = 1/f_target``: a cycle of ``N`` frames with one RD frame averages
   ``(t_RD + (N−1)·t_FD)/N``, which is ≤ ``τ`` exactly when
   ``N ≥ (t_RD − t_FD)/(τ − t_FD)``. So the RD runs once every
   ``N = ceil((t_RD − t_FD)/(τ − t_FD))`` frames whenever ``t_RD > τ``, and every frame
   when it can keep up. The times are those of whole loop steps on RD and on FD frames
   (detector plus the loop's own work), since it is the step that must fit in ``τ``.
   (A fixed-share schedule replaces this rule in ablations.)
2. **Quality gate.** While ``Q_t < τ_low`` the FD is suppressed — an FD whose template
   the RD no longer refreshes from good boxes would spread the error — until ``Q_t``
   recovers above ``τ_high``. Not in fixed-share mode, which must hold its share: the
   gate adds RD frames exactly where the FD struggles, which is a different experiment.

The **economy** schedule (an extension) replaces rule 1 where the RD could run on every
frame: it spends the RD where it is needed rather than where it fits. The FD runs for
``N_econ − 1`` frames between RD frames, and ``N_econ`` is learnt on the run: on the RD
frame that ends an FD run the loop also runs the FD, still trained from before the run,
and reports whether the two agreed (:meth:`Switch.agreement`); an agreement lengthens the
next FD run by one frame (up to ``max_fd_run``), a disagreement — or an FD detection the
loop had to replace by an RD one (:meth:`Switch.fallback`) — halves it. With no FD run to
judge (``N_econ`` = 1), every ``PROBE_AFTER`` RD frames try a one-frame FD run again. And
an FD run starts only from an RD frame whose detection was confident (:meth:`Switch.vouch`):
the FD is re-trained on that box, and a doubtful one — the target half hidden, a
look-alike, an occluder the RD has begun to follow — would teach it the wrong thing. So a
sequence the FD follows well settles at long FD runs, one it does not (fast motion,
rotation, clutter) at the RD on nearly every frame, with no threshold fitted to either.
The speed rule's ``N`` still bounds it from below: the RD never runs more often than the
frame budget allows.

**The RD budget** (:mod:`hclt_cli.loop.budget`) has the last word on every RD frame the
switch wants: it grants the call by its cause (the gate before the schedule; a LOST frame
before both), and where it refuses, the FD runs (reason ``budget``). Its rate is
``switching.rd_budget`` calls per frame, or less where ``f_target`` implies less: with
step times ``t_RD`` (a frame with one RD call) and ``t_FD`` (a frame with none), a mean
of ``b`` RD calls per frame meets ``τ`` exactly when
``b ≤ (τ − t_FD)/(t_RD − t_FD)`` (:meth:`Switch.implied_budget`), which is the speed
rule's ``1/N`` before rounding. The ablation modes (``rd-only``, ``fd-only``) fix the
detector and are not budgeted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from hclt_cli.loop.budget import Cause, RDBudget
from hclt_cli.params import SwitchingParams

PROBE_AFTER = 3
"""Economy: RD frames in a row after which a one-frame FD run is tried again."""

SCHEDULE_SHARE = 0.4
"""The budget schedule: the share of the budget's rate spent on re-anchoring the FD at
fixed intervals (0.1 of the frames at ``rd_budget`` 0.25); the rest is left to the calls
the frames ask for — the FD's doubts and a loss. Over five first boxes per sequence, a
fixed sparse re-anchoring with the doubts answered was at least as accurate as the
economy's learnt intervals at the same budget, and cheaper (``docs/design-choices.md``)."""


class Choice(str, Enum):
    RD = "RD"
    FD = "FD"


def interleave_interval(t_rd: float, t_fd: float, tau: float, max_interval: int) -> int:
    """``N``: frames per RD frame so that the mean step time meets ``tau`` (1 = RD every
    frame), at most ``max_interval``."""
    if t_rd <= tau:
        return 1
    if tau <= t_fd:
        return max_interval
    return min(max_interval, max(1, math.ceil((t_rd - t_fd) / (tau - t_fd) - 1e-9)))


@dataclass(frozen=True, slots=True)
class Decision:
    choice: Choice
    reason: str
    """``schedule`` (speed rule), ``economy``, ``gate`` (quality gate forced RD), ``share``
    (fixed schedule), ``mode`` (rd-only / fd-only), ``cap`` (longest FD run reached),
    ``budget`` (the budget schedule), ``confirm`` (the budget schedule: the last RD
    detection was too unsure for the FD to take over from it), ``refused`` (the RD was wanted, the budget refused
    it: the FD runs)."""
    interval: int
    """The current interleaving ``N``: one RD frame every ``N`` (the economy's ``N_econ``
    when that schedule runs)."""


EARLY_DUE = 0.5
"""The budget schedule: how due its next re-anchoring must be to be taken early, on a
frame whose RD runs for another target anyway: half its credit, or half the longest FD
run. A re-anchoring is moved by at most half its interval."""


class Switch:
    """Decides RD or FD for each frame and keeps the timing and gate state for it."""

    def __init__(self, params: SwitchingParams, budget: RDBudget | None = None) -> None:
        self.params = params
        self.budget = budget or RDBudget(None, params.rd_budget_window)
        """Grants the RD frames this switch wants (shared with the rest of the loop)."""
        self.t_rd: float | None = None
        self.t_fd: float | None = None
        self.t_narrow: float | None = None
        """Step time with one RD call over the RD's narrower region (EMA; None until one ran)."""
        self.gated = False
        self.since_rd = 0
        self._share_credit = 0.0
        self.economy_interval = 1
        """``N_econ``: one RD frame every this many frames (economy schedule)."""
        self._rd_run = 0
        """RD frames in a row at ``N_econ`` = 1, towards the next probe."""
        self._rd_confidence = 1.0
        """The last RD detection's confidence: the FD takes over only from a confident one."""

    def reset(self) -> None:
        """A new track (init, or a recovery hand-back): the FD has to earn its runs again.
        At init the budget starts full too; a hand-back keeps what the loss left of it."""
        self.gated = False
        self.since_rd = 0
        self._share_credit = 0.0
        self.economy_interval = 1
        self._rd_run = 0
        self._rd_confidence = 1.0

    @property
    def gating(self) -> bool:
        """The quality gate is on: not in a fixed share, which must hold its share, nor in
        the budget schedule, whose doubts already call the RD where the FD fails."""
        return self.params.rd_share == 0 and self.params.schedule != "budget"

    @property
    def economy(self) -> bool:
        """The economy schedule is the one choosing (not an ablation mode or a fixed share)."""
        p = self.params
        return p.schedule == "economy" and p.mode == "hybrid" and p.rd_share == 0

    def agreement(self, agrees: bool) -> None:
        """On the RD frame that ends an FD run (economy schedule): whether the FD, run on
        the same frame, agreed with the RD. Lengthens the next FD run by one frame, or
        halves it."""
        self._rd_run = 0
        if agrees:
            self.economy_interval = min(self.economy_interval + 1, self.params.max_fd_run + 1)
        else:
            self.economy_interval = max(1, self.economy_interval // 2)

    def observe(self, rd_calls: int, seconds: float, narrow_calls: int = 0) -> None:
        """Fold one step's time into ``t_RD`` or ``t_FD`` (EMA): a step without an RD
        call is an FD frame; one with ``k`` calls counts as an RD frame of one call, its
        time beyond ``t_FD`` divided by ``k``. A step with a call over the RD's narrower
        region folds into ``t_narrow`` instead: ``t_RD`` is what a usual call's step takes,
        and the two decide whether the narrower call is worth it (:meth:`narrow_pays`)."""
        a = self.params.time_ema
        if rd_calls == 0:
            self.t_fd = seconds if self.t_fd is None else a * self.t_fd + (1 - a) * seconds
            return
        if narrow_calls:
            self.t_narrow = seconds if self.t_narrow is None else a * self.t_narrow + (1 - a) * seconds
            return
        if rd_calls > 1 and self.t_fd is not None:
            seconds = self.t_fd + (seconds - self.t_fd) / rd_calls
        self.t_rd = seconds if self.t_rd is None else a * self.t_rd + (1 - a) * seconds

    def narrow_pays(self, region: float) -> bool:
        """Whether a check over the RD's narrower ``region`` (a share of the usual search's
        side) is the one to make: a step with a usual RD call takes longer than the frame
        interval ``1/f_target`` (on a camera at that rate it misses the next frame) and one
        with the narrower call would not. Where both miss frames, the target moves more
        than a frame's worth between the frames taken, the regime in which the narrower
        region lost targets that the usual one kept. Until a narrower call has been timed
        its step is estimated from the usual one's, the RD's share scaling with the crop's
        area."""
        tau = 1.0 / self.params.f_target
        if self.t_rd is None or self.t_rd <= tau:
            return False
        if self.t_narrow is not None:
            return self.t_narrow <= tau
        base = self.t_fd if self.t_fd is not None and self.t_fd < self.t_rd else 0.0
        return base + (self.t_rd - base) * region**2 <= tau

    def interval(self) -> int:
        if self.t_rd is None or self.t_fd is None:
            return 1
        return interleave_interval(self.t_rd, self.t_fd, 1.0 / self.params.f_target, self.params.max_fd_run + 1)

    def implied_budget(self) -> float | None:
        """The RD calls per frame that ``f_target`` allows at the current step times:
        ``(τ − t_FD)/(t_RD − t_FD)``, at least one call every ``max_fd_run + 1`` frames
        (as the speed rule); None before both times are known or when the RD costs no
        more than the FD."""
        if self.t_rd is None or self.t_fd is None or self.t_rd <= self.t_fd:
            return None
        floor = 1.0 / (self.params.max_fd_run + 1)
        return max(floor, (1.0 / self.params.f_target - self.t_fd) / (self.t_rd - self.t_fd))

    def budget_rate(self) -> float | None:
        """The budget's rate for the next frame: ``rd_budget`` (0: none) or what
        ``f_target`` implies, whichever is lower; None (unbounded) in the ablation modes."""
        p = self.params
        if p.mode != "hybrid":
            return None
        rates = [r for r in (p.rd_budget or None, self.implied_budget()) if r is not None]
        return min(rates) if rates else None

    def vouch(self, confidence: float) -> None:
        """After an RD frame: its detection's confidence. The FD takes over on the next
        frame only from a detection at least ``fd_fallback_score`` confident in the
        economy schedule, at least ``fd_takeover_score`` in the budget schedule; below,
        the RD runs again."""
        self._rd_confidence = confidence

    def fallback(self, replaced: bool) -> None:
        """The FD's detection on this frame was uncertain (or strayed): the economy's next
        FD run is halved. ``replaced``: the loop replaced it by an RD detection, which
        counts as this cycle's RD frame (and, in fixed-share mode, spends the share's
        credit), so the RD moves to where it was needed instead of adding to it."""
        if replaced:
            self.since_rd = 0
            if self.params.rd_share > 0 or self.params.schedule == "budget":
                self._share_credit -= 1.0
        self.economy_interval = max(1, self.economy_interval // 2)

    @property
    def early_due(self) -> bool:
        """The budget schedule's next re-anchoring is at least :data:`EARLY_DUE` due, by
        its credit or by the longest FD run (``max_fd_run``), so that :meth:`take_early`
        moves it by at most that share of its interval."""
        p = self.params
        if p.mode != "hybrid" or p.schedule != "budget" or p.rd_share > 0:
            return False
        return (self._share_credit >= EARLY_DUE - 1e-9
                or self.since_rd >= EARLY_DUE * (p.max_fd_run + 1) - 1e-9)

    def take_early(self) -> bool:
        """The schedule's next re-anchoring on this frame, after an FD detection that did
        not doubt itself (see :mod:`hclt_cli.loop.multi`: another target's RD runs on the
        frame too); whether the budget granted it. Granted, it starts a new FD run and
        spends a call of the schedule's credit, as the budget schedule's own call does."""
        if not self.budget.grant(Cause.SCHEDULE):
            return False
        self.since_rd = 0
        self._share_credit -= 1.0
        return True

    def update_gate(self, q_t: float) -> bool:
        """Hysteresis on ``Q_t``: gate on below ``τ_low``, off above ``τ_high``."""
        if self.gated and q_t > self.params.tau_high:
            self.gated = False
        elif not self.gated and q_t < self.params.tau_low:
            self.gated = True
        return self.gated

    def choose(self, q_t: float, lost: bool = False) -> Decision:
        """The detector for this frame, given the quality after the previous frame and
        whether the target is LOST: the schedule's choice (:meth:`_want`), an RD frame
        only where the budget grants it. The first decision of a frame: the budget's
        credit for the frame accrues here."""
        rate = self.budget_rate()
        self.budget.next_frame(rate)
        decision = self._want(q_t, self.budget.schedule_rate())
        if decision.choice is Choice.RD:
            cause = (Cause.LOST if lost else Cause.GATE if decision.reason == "gate"
                     else Cause.DOUBT if decision.reason == "confirm" else Cause.SCHEDULE)
            if not self.budget.grant(cause):
                decision = Decision(Choice.FD, "refused", decision.interval)
        self._advance(decision)
        return decision

    def _want(self, q_t: float, rate: float | None) -> Decision:
        """What the schedule asks for on this frame, before the budget (whose rate this
        frame, as far as this schedule may plan on it, is ``rate``)."""
        p = self.params
        n = self.interval()
        gated = self.gating and self.update_gate(q_t)
        if p.mode == "rd-only":
            decision = Decision(Choice.RD, "mode", n)
        elif p.mode == "fd-only":
            decision = Decision(Choice.FD, "mode", n)
        elif gated:
            decision = Decision(Choice.RD, "gate", n)
        elif self.since_rd >= p.max_fd_run:
            decision = Decision(Choice.RD, "cap", n)
        elif p.schedule == "budget" and self.since_rd == 0 and self._rd_confidence < p.fd_takeover_score:
            decision = Decision(Choice.RD, "confirm", n)
        elif p.rd_share > 0 or p.schedule == "budget":
            share = p.rd_share if p.rd_share > 0 else SCHEDULE_SHARE * (rate if rate is not None else 1.0)
            self._share_credit += share
            take = self._share_credit >= 1.0 - 1e-9
            decision = Decision(Choice.RD if take else Choice.FD, "share" if p.rd_share > 0 else "budget", n)
        elif self.economy:
            every = max(n, self.economy_interval)
            due = self.since_rd + 1 >= every or (self.since_rd == 0 and self._rd_confidence < p.fd_fallback_score)
            decision = Decision(Choice.RD if due else Choice.FD, "economy", every)
        else:
            decision = Decision(Choice.RD if self.since_rd + 1 >= n else Choice.FD, "schedule", n)
        return decision

    def _advance(self, decision: Decision) -> None:
        """The schedule's state after this frame's decision."""
        if decision.choice is Choice.RD:
            self.since_rd = 0
            if decision.reason in ("share", "budget"):
                self._share_credit -= 1.0
            if decision.reason == "economy" and self.economy_interval == 1:
                self._rd_run += 1
                if self._rd_run >= PROBE_AFTER:
                    self._rd_run, self.economy_interval = 0, 2
        else:
            self.since_rd += 1
