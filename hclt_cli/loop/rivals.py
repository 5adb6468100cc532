"""The other targets of a multi-target loop, so that two tracks do not end on one object.

Each target's loop tracks on its own, and nothing in its RD, FD or quality score knows
that a box another target holds is taken: a target that leaves the view beside another,
or is hidden behind it, is "found" on the other one, whose look its RD and FD accept at
fair confidence, and from then on two tracks follow one object. Multi-object trackers
refuse such a move, and so does the loop: a detection that lands on a rival's box
(their overlap at least :data:`OVERLAP` of the smaller box) from a box that did not
overlap it is held, as an unproven jump is, when it looks more like the rival than like
the target — its colour histogram closer to the rival's first one than to its own. A
target that passes in front of another keeps its own look and moves on; one that walked
onto the other is held, and its quality, scored on a box that is not its target, takes
it to LOST. While LOST, no place on a rival's box ends the loss, whatever it looks like:
a box much larger than the rival's, around it, looks like the background, and the
background may pass for the lost target's colours. A rival the target lay on when the
loss began is exempt: targets nested by nature (a face inside its person) stay so.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from hclt_cli.geometry import Box
from hclt_cli.loop.quality import HistogramSimilarity

OVERLAP = 0.5
"""Share of the smaller box two boxes must cover of each other to be on one object."""


@dataclass(frozen=True, slots=True)
class Rival:
    """Another target as the frame starts: which one, its box (in the loop's working
    pixels) and the histogram of its first box (None where that box was too small for one)."""

    target: int
    box: Box
    template: np.ndarray | None


def overlap(a: Box, b: Box) -> float:
    """The intersection of ``a`` and ``b`` as a share of the smaller one's area."""
    ax1, ay1, ax2, ay2 = a.xyxy()
    bx1, by1, bx2, by2 = b.xyxy()
    inter = max(0.0, min(ax2, bx2) - max(ax1, bx1)) * max(0.0, min(ay2, by2) - max(ay1, by1))
    smaller = min(a.area, b.area)
    return inter / smaller if smaller > 0 else 0.0


class RivalCheck:
    """One target's view of the others: which boxes are taken on the current frame."""

    def __init__(self, histogram: HistogramSimilarity) -> None:
        self.histogram = histogram
        self.rivals: tuple[Rival, ...] = ()
        """The other targets on the frame about to be stepped (none: this loop tracks one)."""
        self._entangled: frozenset[int] = frozenset()
        """The rivals this target lay on when its loss began: their places stay open to it."""

    def see(self, rivals: Iterable[Rival]) -> None:
        """The other targets as the next frame starts (replaced whole, so that a search on
        its worker reads one frame's set)."""
        self.rivals = tuple(rivals)

    def takes(self, frame: np.ndarray, box: Box, last: Box, own_similarity: float) -> bool:
        """Whether ``box``, reached from ``last``, is a rival's place rather than this
        target's: it moved onto a rival's box, and its look (``own_similarity``, its
        ``H_k``) is closer to the rival's first histogram than to its own."""
        return any(overlap(last, rival.box) < OVERLAP and self._claims(rival, frame, box, own_similarity)
                   for rival in self.rivals)

    def lost_at(self, box: Box) -> None:
        """A loss begins from ``box``: a rival that box lay on is this target's neighbour
        by nature (a face inside its person, a plate on its car), and the lost target may
        come back on it."""
        self._entangled = frozenset(r.target for r in self.rivals if overlap(box, r.box) >= OVERLAP)

    def found(self) -> None:
        """The loss is over."""
        self._entangled = frozenset()

    def occupied(self, box: Box) -> bool:
        """Whether ``box`` lies on a rival's box (their overlap at least :data:`OVERLAP`),
        other than one this target lay on when its loss began."""
        return any(overlap(box, rival.box) >= OVERLAP for rival in self.rivals if rival.target not in self._entangled)

    def guarding(self, proof: Callable[[np.ndarray, Box], bool]) -> Callable[[np.ndarray, Box], bool]:
        """``proof`` of a new place for a lost target (a search's find, an RD detection
        that would end the loss), refusing also any place on a rival's box: the lost
        target may come back beside the rival, and a return onto it waits until the two
        are apart. The rivals are read when the proof runs, so it follows them while the
        loss lasts."""
        def proven(frame: np.ndarray, box: Box) -> bool:
            return proof(frame, box) and not self.occupied(box)

        return proven

    def _claims(self, rival: Rival, frame: np.ndarray, box: Box, own_similarity: float) -> bool:
        return (rival.template is not None and overlap(box, rival.box) >= OVERLAP
                and self.histogram.similarity_to(rival.template, frame, box) > own_similarity)
