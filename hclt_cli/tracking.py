"""The contracts trackers meet — a whole tracker's (``init`` once, then ``track`` every
frame) and a run's stepper's (``step`` with the frame's index and time) — and the
registry of trackers that are not a single detector (the OpenCV baselines).

A leaf module: the detector-backed trackers, the hybrid loop and the baselines all
depend on it, and the builder in :mod:`hclt_cli.trackers` on them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar

from hclt_cli.detectors.base import Frame
from hclt_cli.geometry import Box
from hclt_cli.runtime.config import RuntimeConfig


@dataclass(slots=True)
class TrackResult:
    """One frame's answer: the box, a confidence for long-term evaluation (0 when the
    tracker says the target is lost), the time of the tracker call, and open extras."""

    box: Box
    score: float
    time_s: float
    info: dict[str, Any] = field(default_factory=dict)


class Tracker(Protocol):
    name: str

    def init(self, frame: Frame, box: Box) -> Any:
        """Start on ``box``; may return the init frame's record (the hybrid does)."""

    def track(self, frame: Frame) -> TrackResult: ...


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
