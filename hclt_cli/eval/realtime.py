"""Real-time scoring: what a tracker answers when the frames do not wait for it.

A camera delivers frame ``i`` at ``i / fps`` whether the tracker is ready or not. The
VOT challenge's real-time experiment (VOT-RT) scores that by zero-order hold: a frame
that arrives while the tracker is still busy is answered with the tracker's last box.
The rule here, :class:`FrameArrivals`:

* frame ``i`` arrives at ``i / fps`` (frame 0, the init frame, at 0);
* a tracker that is free when a frame arrives takes it, and is busy for the step's
  cost from then on; a step that ends exactly when the next frame arrives is in time;
* a frame that arrives while the tracker is busy is *stale*: it is answered with the
  box (and confidence) of the last frame the tracker took, as the VOT toolkit repeats
  the late answer for the frames it skipped. So a step 2.5 frame intervals long
  answers the two frames after it with its own box, and the tracker takes the third;
* ``grace`` (VOT's option): the first ``grace`` late steps, the init included, are
  forgiven — the tracker is free again for the next frame — as the toolkit forgives a
  tracker's start-up.

Where this departs from the VOT toolkit (0.9.0), on purpose: the toolkit measures the
wall clock, so its result changes with the machine and its load; here the step costs
are modelled (:mod:`hclt_cli.eval.step_costs`), so the result is the same on any machine.
And the toolkit drops the part of an interval that a late step overran by (after a step
2.5 intervals long it skips one frame, not two, and sends the next one while the tracker
would still be busy); here the tracker is busy for the whole of its step.
A late answer is credited to the frame it was computed on, as in VOT-RT; a streaming
benchmark (STARE, Streaming Perception) would answer that frame too with the previous
box, since the answer arrives after the frame.

Plain arithmetic, no knowledge of trackers, files or clocks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hclt_cli.errors import InputError
from hclt_cli.geometry import Box

EPSILON_S = 1e-9
"""A step that ends within this of a frame's arrival ends in time for it: costs are sums
of milliseconds, which floating point does not add exactly."""

DEFAULT_NATIVE_FPS = 20.0
"""The rate of a sequence whose files give none, under ``--realtime native``: the VOT
toolkit's default for its real-time experiment (``realtime.fps``)."""

NATIVE = "native"


@dataclass(frozen=True)
class RealtimeSetting:
    """How an evaluation's frames arrive: ``fps`` frames per second (None: each sequence's
    own rate, :func:`native_rate`), and VOT's ``grace``."""

    fps: float | None
    grace: int = 0

    @property
    def label(self) -> str:
        """The setting as a folder name: ``60fps-grace0``, ``native-grace3``."""
        rate = NATIVE if self.fps is None else f"{self.fps:g}fps"
        return f"{rate}-grace{self.grace}"

    def describe(self) -> dict[str, Any]:
        return {"fps": NATIVE if self.fps is None else self.fps, "grace": self.grace}


def parse_realtime(text: str, grace: int) -> RealtimeSetting:
    """``--realtime FPS|native`` → a setting; anything else is one :class:`InputError`."""
    if text.strip().lower() == NATIVE:
        return RealtimeSetting(None, grace)
    try:
        fps = float(text)
    except ValueError:
        fps = math.nan
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"--realtime expects a frame rate > 0 or 'native', got {text!r}")
    return RealtimeSetting(fps, grace)


def native_rate(sequence_folder: Path, dataset: str) -> tuple[float, str]:
    """A sequence's own frame rate and where it comes from: the ``fps=`` line of a VOT
    ``sequence`` file, else the rate the benchmark's name fixes (NfS's 30 and 240 FPS sets,
    UAV123@10fps), else :data:`DEFAULT_NATIVE_FPS`, as the VOT toolkit assumes."""
    described = sequence_folder / "sequence"
    if described.is_file():
        for line in described.read_text(encoding="utf-8", errors="replace").splitlines():
            key, _, value = line.partition("=")
            if key.strip() == "fps":
                try:
                    fps = float(value)
                except ValueError:
                    break
                if math.isfinite(fps) and fps > 0:
                    return fps, "sequence file"
                break
    fixed = {"nfs": 30.0, "nfs240": 240.0, "uav123_10fps": 10.0}
    if dataset in fixed:
        return fixed[dataset], f"the {dataset} benchmark"
    return DEFAULT_NATIVE_FPS, "none in its files: the VOT toolkit's default"


class FrameArrivals:
    """The arrival and answer rule (module docstring) for one sequence: ask
    :meth:`takes` when each frame arrives, and :meth:`took` with the cost of each frame
    taken. The init frame (0) is always taken."""

    def __init__(self, fps: float, grace: int = 0) -> None:
        if not (math.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be > 0, got {fps}")
        self.fps = fps
        self.interval_s = 1.0 / fps
        self.grace_left = grace
        self.free_at_s = 0.0
        """When the tracker finishes the step it is on."""

    def arrival_s(self, index: int) -> float:
        return index / self.fps

    def takes(self, index: int) -> bool:
        """Whether the tracker is free when frame ``index`` arrives."""
        return self.free_at_s <= self.arrival_s(index) + EPSILON_S

    def took(self, index: int, cost_s: float) -> float:
        """The tracker took frame ``index`` and its step costs ``cost_s``; returns when
        the tracker is free again (sooner than the cost says for a forgiven grace step)."""
        start = self.arrival_s(index)
        if cost_s > self.interval_s + EPSILON_S and self.grace_left > 0:
            self.grace_left -= 1
            self.free_at_s = start
        else:
            self.free_at_s = start + cost_s
        return self.free_at_s


@dataclass(frozen=True)
class HeldAnswers:
    """Every frame's answer under zero-order hold: ``boxes[i]`` and ``scores[i]`` are
    those of frame ``source[i]``, the last frame the tracker answered at or before ``i``;
    frame ``i`` is stale where ``source[i] != i``."""

    boxes: tuple[Box, ...]
    scores: tuple[float, ...]
    source: tuple[int, ...]

    @property
    def stale(self) -> tuple[bool, ...]:
        return tuple(s != i for i, s in enumerate(self.source))

    @property
    def processed(self) -> int:
        """Frames the tracker answered itself (the init frame included)."""
        return sum(s == i for i, s in enumerate(self.source))


def hold_last(frames: int, answered: Sequence[tuple[int, Box, float]]) -> HeldAnswers:
    """The answers to ``frames`` frames from the ``(index, box, score)`` of the frames a
    tracker answered (frame 0 among them), as VOT-RT scores a run: a frame it did not
    answer gets the box of the last one it did. Answers past ``frames`` are ignored."""
    by_index = {index: (box, score) for index, box, score in answered if 0 <= index < frames}
    if frames and 0 not in by_index:
        raise ValueError("the init frame (0) has no answer")
    boxes: list[Box] = []
    scores: list[float] = []
    source: list[int] = []
    for i in range(frames):
        if i in by_index:
            box, score = by_index[i]
            boxes.append(box)
            scores.append(score)
            source.append(i)
        else:
            boxes.append(boxes[-1])
            scores.append(scores[-1])
            source.append(source[-1])
    return HeldAnswers(tuple(boxes), tuple(scores), tuple(source))
