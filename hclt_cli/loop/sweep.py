"""The global sweep: RD searches on LOST frames, over tiles that cover the image.

Why it exists beside the distracted search. The fan search runs only once the hysteresis
has declared LOST, and on the recovery bench most losses are never declared: while the
target is hidden, ViTTrack settles on the background next to where it was, and its score
there overlaps what the same targets score when visible (docs/recovery-bench.md). Worse,
when the target comes back out of the Siamese search region (a jump, or a return after
walking on while hidden), nothing ever looks where it is. The sweep looks everywhere, a
tile per LOST frame, and moves the track only to a place whose RD score clearly beats the
current box's. While the loop's own search at the last box still has its footing it may
be following a target the RD is unsure of, and both draw on one RD budget, so a tile then
goes to every ``footed_interval``-th LOST frame only (:meth:`GlobalSweep.due`).

Tiles. The RD searches a square of side ``4·sqrt(w·h)·search_scale`` around a centre
(``search_scale`` 1.5: the widest the Siamese RDs still localise well at). The tile
centres form a grid whose neighbours are at most half a side apart, so every point between
the outermost centres lies in the inner half of some tile, where the detectors' cosine
window weighs little, and every point of the image lies in some tile.
They are visited nearest-first from where the track was when the round began, because a
target that was just lost is most likely close by, then round and round; a new track
(a hand-over, the end of a loss) starts a new round.

Acceptance, in two steps, both at the target size at init (the template's): the tile's
best detection's confidence must reach ``floor`` and beat the current box's by ``margin``;
then the RD searches again at the normal scale, centred on that detection, and the result
must still reach ``floor`` and lie elsewhere than the current box (IoU < 0.5). The second
look is the RD's usual search, with the localisation the wide one lacks; the margin is a
precaution against trading the target for a distractor that scores about the same.

Plain single-threaded code with no knowledge of the loop beyond an RD and numbers.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hclt_cli.detectors.base import Frame, ReliableDetector
from hclt_cli.geometry import Box
from hclt_cli.loop.budget import Cause, RDBudget
from hclt_cli.params import SweepParams

SAME_PLACE_IOU = 0.5
"""A re-detection overlapping the current box this much is the current track, not a new
place: the sweep has nothing to add there."""


def search_side(size: tuple[float, float], search_scale: float) -> float:
    """Side of the square the Siamese RDs search for a target of ``size``:
    ``4·sqrt(w·h)·search_scale`` (OSTrack's and SiamRPN's search factor 4)."""
    return 4.0 * math.sqrt(size[0] * size[1]) * search_scale


def tile_centres(image_size: tuple[int, int], side: float, start: tuple[float, float]) -> list[tuple[float, float]]:
    """Centres of square tiles of ``side`` covering an image of ``image_size`` = (W, H):
    per axis, evenly spaced from ``side/2`` to ``length − side/2`` at most ``side/2``
    apart (one centred tile where the image is not longer than a side); ordered by
    distance from ``start``, nearest first."""

    def axis(length: int) -> list[float]:
        if length <= side:
            return [length / 2.0]
        count = math.ceil((length - side) / (side / 2.0)) + 1
        return [float(v) for v in np.linspace(side / 2.0, length - side / 2.0, count)]

    width, height = image_size
    centres = [(x, y) for y in axis(height) for x in axis(width)]
    return sorted(centres, key=lambda c: math.dist(c, start))


@dataclass(frozen=True, slots=True)
class SweepResult:
    """One frame's sweep: the tile searched, its best confidence, and the box it moved
    the track to (None when it did not)."""

    center: tuple[float, float]
    side: float
    score: float
    """The confidence of the tile's best detection."""
    found: Box | None = None
    q_cand: float = math.nan
    """``clip(c_det/θ_p, 0, 1)`` of the re-detection that was accepted."""


class GlobalSweep:
    """Tile after tile on the frames the loop is in doubt, one round after another."""

    def __init__(self, rd: ReliableDetector, params: SweepParams, theta_p: float) -> None:
        self.rd, self.params, self.theta_p = rd, params, theta_p
        self.size: tuple[float, float] | None = None
        self._tiles: list[tuple[float, float]] = []
        self._next = 0

    def reset(self, size: tuple[float, float]) -> None:
        """A new track: ``size`` is the target size the sweep searches with (the init
        box's: sizes later in a sequence may already have shrunk onto the background)."""
        self.size = size
        self.stop()

    def stop(self) -> None:
        """End the round: the next :meth:`step` starts a new one, nearest its box first.
        For a new track (a hand-over, the end of a loss), not for a confident frame."""
        self._tiles, self._next = [], 0

    def due(self, frames_lost: int, search_shrunk: bool) -> bool:
        """Whether the ``frames_lost``-th LOST frame gets a tile: every one once the loop's
        own search at the last box has lost its footing, every ``footed_interval``-th
        while it still has it. That search may still be following a target the RD is
        unsure of (a flung book: the RD's box stays the book's size and half follows it),
        and its calls and the tiles' come from one budget: a tile on every frame empties
        the bucket in half the frames, after which the search runs only at the budget's
        rate and the box is held in between while the target moves."""
        return search_shrunk or frames_lost % self.params.footed_interval == 0

    def step(self, frame: Frame, box: Box, own_confidence: float,
             looks_like_target: Callable[[Frame, Box], bool] | None, budget: RDBudget) -> SweepResult | None:
        """Search the next tile of ``frame``; ``box`` and ``own_confidence`` are the
        current track's box and its detection's confidence. Starts a round from ``box`` if
        none is running. ``looks_like_target``: a further proof a found place must pass
        (the loop's appearance check); a place that fails it is passed over and the round
        goes on. Each RD call is asked of ``budget`` (a tile as a sweep call, its
        confirmation as a hand-over's proof); None when it granted no tile, and a tile
        whose confirmation it refused is searched again next time."""
        assert self.size is not None, "reset() first"
        p = self.params
        if not budget.grant(Cause.SWEEP):
            return None
        side = search_side(self.size, p.search_scale)
        if not self._tiles:
            h, w = frame.shape[:2]
            self._tiles = tile_centres((w, h), side, box.center)
        center = self._tiles[self._next]
        wide = self.rd.detect(frame, center, self.size, search_scale=p.search_scale)
        if wide.confidence < p.floor or wide.confidence <= own_confidence + p.margin:
            self._advance()
            return SweepResult(center, side, wide.confidence)
        if not budget.grant(Cause.HANDOVER):
            return SweepResult(center, side, wide.confidence)
        self._advance()
        near = self.rd.detect(frame, wide.box.center, self.size)
        if near.confidence < p.floor or near.box.iou(box) >= SAME_PLACE_IOU:
            return SweepResult(center, side, wide.confidence)
        if looks_like_target is not None and not looks_like_target(frame, near.box):
            return SweepResult(center, side, wide.confidence)
        self.stop()
        return SweepResult(center, side, wide.confidence, near.box,
                           min(max(near.confidence / self.theta_p, 0.0), 1.0))

    def _advance(self) -> None:
        self._next = (self._next + 1) % len(self._tiles)
