"""The contracts trackers meet — a whole tracker's (``init`` once, then ``track`` every
frame) and a run's stepper's (``step`` with the frame's index and time) — their one
answer type, and the registry of trackers that are not a single detector (the OpenCV
baselines).

A leaf module: the detector-backed trackers, the hybrid loop and the baselines all
depend on it, and the builder in :mod:`hclt_cli.trackers` on them. It knows the hybrid's
per-frame record and its LOST state only as the types they are, so that every tracker,
the evaluation and the library answer with the same :class:`TrackResult`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Generic, Protocol, TypeVar

from hclt_cli.detectors.base import Frame
from hclt_cli.geometry import Box
from hclt_cli.runtime.config import RuntimeConfig

R = TypeVar("R")
"""The type of a result's ``record``: the hybrid's :class:`~hclt_cli.loop.record.FrameRecord`
(``TrackResult[FrameRecord]``, built by ``FrameRecord.result``); nothing for other trackers."""


@dataclass(frozen=True, slots=True)
class TrackResult(Generic[R]):
    """One frame's answer, from any tracker: what ``hclt eval`` scores and what the
    library returns.

    ``score`` is a confidence for long-term evaluation, 0 while the tracker says the
    target is lost; ``lost`` says so as a flag, so that no caller has to read it from a
    score or a state name. ``time_s`` is the time of the tracker call (0 in the answer to
    ``init``, which is the box given). ``record`` is the hybrid's full per-frame record
    (None for other trackers), the one its CSV and MCAP logs are written from — typed by
    the parameter, so that this contract need not import the loop that fills it; ``info``
    holds a plain tracker's own extras (whether a sparse baseline's RD ran, ``rd_frame``;
    a detector's ``penalized_score``).
    """

    box: Box
    score: float
    time_s: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)
    record: R | None = None
    lost: bool = False


class Tracker(Protocol):
    name: str

    def init(self, frame: Frame, box: Box) -> Any:
        """Start on ``box``; may return the init frame's record (the hybrid does)."""

    def track(self, frame: Frame) -> TrackResult[Any]: ...


R_out = TypeVar("R_out", covariant=True)
"""What a stepper returns for a frame: a :class:`~hclt_cli.loop.record.FrameRecord`, or
several targets' records together (:class:`~hclt_cli.loop.targets.FrameTargets`)."""


class Stepper(Protocol[R_out]):
    """What a run drives after the init frame: the hybrid loop, several targets' loops,
    or ``hclt profile``'s timed wrapper around one."""

    def step(self, frame: Frame, frame_index: int | None = None, timestamp: float = ...) -> R_out: ...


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
