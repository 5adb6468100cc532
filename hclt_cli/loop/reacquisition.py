"""Finding a lost target again: what the loss was, what a return must prove, and the
searches that run while it lasts.

A loss is declared ``N_bad`` frames after it happened, by which time the box is already
the detector's wrong guess; so it is dated to the last frame that was not bad, and the
searches start from that frame's box and velocity. The appearance proof is frozen when
the loss is declared, from the colours the track had while it was good.

While the target is LOST, the distracted search (a :class:`~hclt_cli.loop.loss.Recovery`,
on its worker) looks for it, or without one the loop's own global sweep; where either
finds it, tracking restarts there (the loop's decision, not theirs). The searches are
started and stopped here, and the loop steps them on each LOST frame. The recovery is
passed to each call, not kept: the one to run is the loop's own, which a profiler may
have wrapped since the loop was built.
"""

from __future__ import annotations

from hclt_cli.detectors.base import Frame
from hclt_cli.geometry import Box
from hclt_cli.loop.budget import RDBudget
from hclt_cli.loop.loss import LossInfo, Recovery
from hclt_cli.loop.quality import AppearanceReference, HistogramSimilarity
from hclt_cli.loop.rivals import RivalCheck
from hclt_cli.loop.sweep import GlobalSweep, SweepResult

SCREEN_SHARE = 0.5
"""The share of the hand-over's appearance proof a recovery candidate must show before
the RD is called on it: a centroid's box is placed less exactly than the RD's, so the
screen asks half as much of it as the proof asks of the RD's box."""


class Reacquisition:
    """The last frame that was not bad, the loss while it lasts, and the searches for it."""

    def __init__(self, sweep: GlobalSweep | None, appearance: AppearanceReference,
                 histogram: HistogramSimilarity, rivals: RivalCheck) -> None:
        self.sweep = sweep
        """The loop's own global sweep, while LOST, when there is no distracted search to
        run it on its worker."""
        self.appearance, self.histogram = appearance, histogram
        self.rivals = rivals
        """The other targets: a place one of them holds is not a return."""
        self.loss: LossInfo | None = None
        """The current loss (None while the target is tracked)."""
        self._last_good: tuple[int, Box, tuple[float, float]] | None = None
        """(frame, box, velocity) of the last frame that was not bad."""
        self._template_size = (0.0, 0.0)

    def reset(self, index: int, box: Box) -> None:
        """A new track on ``box`` in frame ``index``: the sweep searches with its size."""
        self._template_size = box.size
        if self.sweep is not None:
            self.sweep.reset(box.size)
        self.rivals.found()
        self._last_good, self.loss = (index, box, (0.0, 0.0)), None

    def good(self, index: int, box: Box, velocity: tuple[float, float]) -> None:
        """Frame ``index`` was not bad: a loss from now on happened after it."""
        self._last_good = (index, box, velocity)

    def declare(self, recovery: Recovery | None, frame: Frame, index: int, q_inst: float, sweep: bool) -> None:
        """Frame ``index`` declared a loss with quality ``q_inst``: the recovery, if any,
        starts on it; the template size goes with it where the sweep searches."""
        assert self._last_good is not None, "reset() first"
        last, box, velocity = self._last_good
        self.rivals.lost_at(box)
        proof, screen = self.rivals.guarding(self.appearance.test(self.histogram)), self.appearance.test(
            self.histogram, SCREEN_SHARE * self.appearance.ratio)
        self.loss = LossInfo(last, box, velocity, q_inst, index - last, self._template_size if sweep else None,
                             proof, screen)
        if recovery is not None:
            recovery.start(frame, self.loss)

    def search_shrunk(self, box: Box) -> bool:
        """Whether the loop's own search, at ``box`` while LOST, has lost its footing
        (:meth:`~hclt_cli.loop.loss.LossInfo.search_shrunk`: the other searches then
        share its calls, :data:`~hclt_cli.loop.budget.SEARCH_SHARE`); False while the
        target is tracked."""
        return self.loss is not None and self.loss.search_shrunk(box)

    def proves_return(self, frame: Frame, box: Box, c_term: float, accept_min: float) -> bool:
        """Whether an RD detection on a LOST frame found the target back as surely as a
        recovery hand-back must (``Q_cand = clip(c_det/θ_p)`` at least ``accept_min``,
        and the loss's appearance proof): the loss then ends on this frame. The
        hysteresis would wait for ``M_good`` good frames, and with the RD on a share of
        the frames only, that wait kept the track LOST over a visible target for many
        frames; the proof asks as much of one frame as a hand-over does."""
        assert self.loss is not None
        check = self.loss.looks_like_target
        return c_term >= accept_min and (check is None or check(frame, box))

    def sweep_step(self, frame: Frame, index: int, box: Box, own_confidence: float,
                   budget: RDBudget) -> SweepResult | None:
        """LOST frame ``index`` of the loop's own sweep (None: there is none, the frame gets
        no tile, or it searched nothing)."""
        if self.sweep is None or self.loss is None:
            return None
        if not self.sweep.due(index - self.loss.frame, self.loss.search_shrunk(box)):
            return None
        return self.sweep.step(frame, box, own_confidence, self.rivals.guarding(self.appearance.test(self.histogram)),
                               budget)

    def resume(self, recovery: Recovery | None, index: int, box: Box) -> None:
        """Tracking resumes at ``box`` in frame ``index``: the loss is over, its searches stop."""
        if self.sweep is not None:
            self.sweep.stop()
        if recovery is not None:
            recovery.stop()
        self.rivals.found()
        self._last_good, self.loss = (index, box, (0.0, 0.0)), None
