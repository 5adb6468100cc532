"""The contract every whole tracker meets (``init`` once, then ``track`` every frame),
its one answer type, and the registry of trackers that are not a single detector (the
OpenCV baselines).

A leaf module: the detector-backed trackers, the hybrid loop and the baselines all
depend on it, and the builder in :mod:`hclt_cli.trackers` on them. It knows the hybrid's
per-frame record and its LOST state only as the types they are, so that every tracker,
the evaluation and the library answer with the same :class:`TrackResult`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from hclt_cli.detectors.base import Frame
from hclt_cli.geometry import Box
from hclt_cli.loop.quality import TrackState
from hclt_cli.loop.record import FrameRecord
from hclt_cli.runtime.config import RuntimeConfig


@dataclass(frozen=True, slots=True)
class TrackResult:
    """One frame's answer, from any tracker: what ``hclt eval`` scores and what the
    library returns.

    ``score`` is a confidence for long-term evaluation, 0 while the tracker says the
    target is lost; ``lost`` says so as a flag, so that no caller has to read it from a
    score or a state name. ``time_s`` is the time of the tracker call (0 in the answer to
    ``init``, which is the box given). ``record`` is the hybrid's full per-frame record
    (None for other trackers), the one its CSV and MCAP logs are written from; ``info``
    holds a plain tracker's own extras (whether a sparse baseline's RD ran, ``rd_frame``;
    a detector's ``penalized_score``).
    """

    box: Box
    score: float
    time_s: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)
    record: FrameRecord | None = None
    lost: bool = False

    @classmethod
    def of_record(cls, record: FrameRecord) -> TrackResult:
        """The answer a hybrid's record gives: its box, its confidence, LOST as ``lost``."""
        return cls(record.box, record.confidence, record.t_step_ms / 1000.0, record=record,
                   lost=TrackState(record.state) is TrackState.LOST)


class Tracker(Protocol):
    name: str

    def init(self, frame: Frame, box: Box) -> Any:
        """Start on ``box``; may return the init frame's record (the hybrid does)."""

    def track(self, frame: Frame) -> TrackResult: ...


TrackerFactory = Callable[[Any, RuntimeConfig], Tracker]
"""``(model_store, runtime) -> Tracker``."""

_REGISTERED: dict[str, tuple[TrackerFactory, str]] = {}


def register_tracker(name: str, summary: str = ""):
    """Register a whole tracker that is not a single detector (the OpenCV baselines)."""

    def wrap(factory: TrackerFactory) -> TrackerFactory:
        _REGISTERED[name] = (factory, summary)
        return factory

    return wrap


def registered_trackers() -> dict[str, tuple[TrackerFactory, str]]:
    """Name → (factory, one-line summary) of every registered whole tracker."""
    return _REGISTERED
