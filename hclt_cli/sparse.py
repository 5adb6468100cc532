"""The RD on a share of the frames without the closed loop: the baselines a budgeted
hybrid must beat at the same RD cost.

- ``skip:<rd>[share=S]``, frame skipping: the RD on a share ``S`` of the frames, spread
  evenly; on the frames between, the last RD box is reported again.
- ``interleave:<rd>[share=S]``: the same RD frames, and KCF on the frames between, re-
  initialised at each RD box and not updated on its own frames (as the hybrid re-trains
  its FD), searching around its own last box.

Either is what a user could put around any tracker in a few lines, so a hybrid that
spends its RD by budget is worth its loop only where it beats both at the same number of
RD calls. Both report the RD's confidence on RD frames and the last one between (the FD's
own on KCF frames).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from hclt_cli.detectors.base import FastDetector, Frame, ReliableDetector
from hclt_cli.errors import ConfigError
from hclt_cli.geometry import Box
from hclt_cli.tracking import TrackResult

SKIP_PREFIX = "skip:"
INTERLEAVE_PREFIX = "interleave:"
PREFIXES = (SKIP_PREFIX, INTERLEAVE_PREFIX)


@dataclass(frozen=True)
class SparseName:
    """A parsed ``skip:<rd>[share=S]`` or ``interleave:<rd>[share=S]``."""

    kind: str
    """``skip`` or ``interleave``."""
    rd: str
    share: float


def is_sparse(name: str) -> bool:
    return name.startswith(PREFIXES)


def parse_sparse_name(name: str) -> SparseName:
    """``skip:lightfc[share=0.25]`` → ``SparseName("skip", "lightfc", 0.25)``; a bad
    name or share is a :class:`ConfigError`."""
    kind, _, body = name.partition(":")
    rd, _, inner = body.partition("[")
    usage = f"expected {kind}:<rd>[share=S] with 0 < S ≤ 1"
    if not rd or not inner.endswith("]"):
        raise ConfigError(f"bad tracker name {name!r}: {usage}")
    key, _, value = inner[:-1].partition("=")
    try:
        share = float(value)
    except ValueError:
        share = float("nan")
    if key.strip() != "share" or not 0.0 < share <= 1.0:
        raise ConfigError(f"bad tracker name {name!r}: {usage}")
    return SparseName(kind, rd, share)


class SparseRD:
    """The RD on every frame its share's credit reaches a whole call (the first tracked
    frame included), and, between, the last box held or the FD."""

    def __init__(self, name: str, rd: ReliableDetector, share: float, fd: FastDetector | None = None) -> None:
        self.name = name
        self.rd, self.fd, self.share = rd, fd, share
        self._box: Box | None = None
        self._score = 1.0
        self._credit = 0.0

    def init(self, frame: Frame, box: Box) -> None:
        self.rd.init(frame, box)
        if self.fd is not None:
            self.fd.init(frame, box)
        self._box, self._score, self._credit = box, 1.0, 1.0 - self.share

    def track(self, frame: Frame) -> TrackResult:
        assert self._box is not None, "init() first"
        t0 = time.perf_counter()
        self._credit += self.share
        rd_frame = self._credit >= 1.0 - 1e-9
        if rd_frame:
            self._credit -= 1.0
            det = self.rd.detect(frame, self._box.center, self._box.size)
            self._box, self._score = det.box, det.confidence
            if self.fd is not None:
                self.fd.update(frame, det.box, rate=1.0)
        elif self.fd is not None:
            det = self.fd.detect(frame, self._box.center, self._box.size)
            self._box, self._score = det.box, det.confidence
        return TrackResult(self._box, self._score, time.perf_counter() - t0, {"rd_frame": rd_frame})
