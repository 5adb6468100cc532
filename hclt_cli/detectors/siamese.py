"""The search every Siamese RD runs, with hooks for what sets each one apart.

A Siamese RD answers :meth:`~hclt_cli.detectors.base.ReliableDetector.detect` in three
steps: cut the search crop around the given centre the way its training cut crops, run
its networks on that crop and the template, and read one box off the maps they give.
The steps differ from network to network; what surrounds them does not — the template
must have been taken, the call is timed in the three parts :class:`Detection` reports
(``crop_s``, ``infer_s``, the rest), and the box's evidence becomes a confidence on the
detector's own :class:`~hclt_cli.detectors.confidence.ScoreScale`. :class:`SiameseRD`
holds that frame once, so a new RD writes only its hooks and the profiler's split means
the same for every RD.

The inference hook is also the one place that knows how the networks run: a detector
that opens them through :func:`~hclt_cli.runtime.backends.open_sessions` (NanoTrack)
runs on whichever backend the runtime names, and the crop and decoding hooks around it
stay the same on each.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

from hclt_cli.detectors.base import Detection, Frame
from hclt_cli.detectors.confidence import ScoreScale
from hclt_cli.geometry import Box

Geometry = TypeVar("Geometry")
"""What a detector's crop hook tells its decoding hook about the crop (its side, its
scale, its window), to map the maps back to the frame."""


@dataclass(frozen=True, slots=True)
class Found:
    """The box one search decoded to, and the scores behind it."""

    box: Box
    score: float
    """Raw score at the chosen location (:attr:`Detection.score`)."""
    penalized: float
    """The score that chose it, after any window or shape penalty."""
    peak: float
    """Raw maximum of the score map."""
    evidence: float
    """What the confidence is read from (a logit)."""


class SiameseRD(ABC, Generic[Geometry]):
    """A Siamese RD: the template taken once by :meth:`init`, then one search per
    :meth:`detect` through the hooks :meth:`_search_crop`, :meth:`_infer` and
    :meth:`_decode`."""

    def __init__(self, name: str, score_scale: ScoreScale) -> None:
        self.name = name
        self.score_scale = score_scale
        self._template: np.ndarray | None = None
        self.narrow_region: float | None = None
        """No narrower search unless a subclass's networks take a smaller input."""

    @abstractmethod
    def init(self, frame: Frame, box: Box) -> None:
        """Take the template from ``box`` in ``frame`` into ``self._template``."""

    def update(self, frame: Frame, box: Box) -> None:
        """No-op: upstream takes the template once, from the first frame."""

    def detect(
        self,
        frame: Frame,
        center: tuple[float, float],
        size: tuple[float, float],
        *,
        search_scale: float = 1.0,
        elapsed: int = 1,
    ) -> Detection:
        """Search around ``center`` for a target of about ``size``, over a region
        ``search_scale`` times the detector's usual one; ``elapsed`` matters only to an RD
        that smooths its size (see :class:`~hclt_cli.detectors.base.ReliableDetector`)."""
        template = self._template
        assert template is not None, "init() first"
        t0 = time.perf_counter()
        search, geometry = self._search_crop(frame, center, size, search_scale)
        t1 = time.perf_counter()
        maps = self._infer(template, search)
        infer_s = time.perf_counter() - t1
        found = self._decode(maps, geometry, frame, center, size, elapsed)
        return Detection(
            box=found.box,
            score=found.score,
            confidence=self.score_scale(found.evidence),
            penalized_score=found.penalized,
            time_s=time.perf_counter() - t0,
            extras={"peak": found.peak, "evidence": found.evidence, "crop_s": t1 - t0, "infer_s": infer_s},
        )

    @abstractmethod
    def _search_crop(
        self, frame: Frame, center: tuple[float, float], size: tuple[float, float], search_scale: float
    ) -> tuple[np.ndarray, Geometry]:
        """The search crop, in the form :meth:`_infer` takes, and what decoding needs to
        know of it. What is done here counts as ``crop_s``."""

    @abstractmethod
    def _infer(self, template: np.ndarray, search: np.ndarray) -> Sequence[np.ndarray]:
        """The maps the networks give for ``search`` against ``template``: ``infer_s``."""

    @abstractmethod
    def _decode(self, maps: Sequence[np.ndarray], geometry: Geometry, frame: Frame,
                center: tuple[float, float], size: tuple[float, float], elapsed: int) -> Found:
        """The box in frame pixels that ``maps`` point to."""
