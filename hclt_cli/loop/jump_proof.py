"""``hysteresis.prove_jumps``: after a doubtful frame, a far jump must prove itself.

After a bad or held frame, a detection that jumps more than a diagonal from the last box
is not followed when it is bad too (a guess elsewhere) or fails the appearance proof (a
look-alike the RD found while the target was away). Anything else is followed, as the RD
alone would follow it.
"""

from __future__ import annotations

import math

from hclt_cli.detectors.base import Frame
from hclt_cli.geometry import Box
from hclt_cli.loop.quality import AppearanceReference, HistogramSimilarity
from hclt_cli.params import HysteresisParams


class JumpProof:
    """Whether the last frame left a doubt, and the test a jump after it must pass."""

    def __init__(self, appearance: AppearanceReference, histogram: HistogramSimilarity) -> None:
        self.appearance, self.histogram = appearance, histogram
        self._doubt = False
        """The last frame was bad or held: a jump now must prove itself."""

    def reset(self) -> None:
        """A new track: no doubt."""
        self._doubt = False

    def held(self) -> None:
        """The last box was reported again on this frame: the next jump must prove itself."""
        self._doubt = True

    def holds(self, frame: Frame, box: Box, last: Box, q_inst: float, params: HysteresisParams) -> bool:
        """Whether this frame's detection at ``box``, of quality ``q_inst``, must not move
        the track from ``last``; a bad frame leaves a doubt for the next either way."""
        bad = q_inst < params.theta_bad
        doubt, self._doubt = self._doubt, bad
        if not params.prove_jumps:
            return False
        if not doubt or math.dist(box.center, last.center) <= last.diag:
            return False
        return bad or not self.appearance.test(self.histogram)(frame, box)
