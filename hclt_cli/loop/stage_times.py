"""Wall-clock times of one loop step and of its stages, for the record's ``t_*_ms`` fields.

The loop runs its stages in a fixed order (:meth:`~hclt_cli.loop.tracker.HCLTracker.step`);
a profile splits a step's time by them and the measured scheduling clock is told the
whole step. Timing them is bookkeeping, not a decision, so it lives here and not in the
loop: the loop only names the stage it is in.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Literal

Stage = Literal["camera", "predict", "detect", "feedforward", "quality", "update", "sweep"]
"""The loop's stages, in the order they run."""


@dataclass(frozen=True, slots=True)
class StageTimes:
    """Milliseconds each stage of one step took (0 for a stage that did not run), and
    the whole step."""

    camera: float = 0.0
    predict: float = 0.0
    detect: float = 0.0
    feedforward: float = 0.0
    quality: float = 0.0
    update: float = 0.0
    sweep: float = 0.0
    step: float = 0.0


class StageTimer:
    """Times one step from its making: each stage inside ``with timer.stage(name)``.

    The timer is its own context manager (``stage`` names the stage and returns the
    timer), so timing a stage allocates nothing: a generator-based context manager per
    stage cost more than some of the stages it timed."""

    def __init__(self) -> None:
        self._start = time.perf_counter()
        self._ms: dict[Stage, float] = {}
        self._name: Stage = "camera"
        self._t = self._start

    def stage(self, name: Stage) -> StageTimer:
        self._name = name
        return self

    def __enter__(self) -> None:
        self._t = time.perf_counter()

    def __exit__(self, *_: object) -> None:
        self._ms[self._name] = (time.perf_counter() - self._t) * 1000.0

    def elapsed_s(self) -> float:
        """Seconds since the step started."""
        return time.perf_counter() - self._start

    def times(self, step_s: float) -> StageTimes:
        """The stages timed so far, with ``step_s`` as the whole step's time."""
        return StageTimes(**self._ms, step=step_s * 1000.0)
