"""The clock live input reads: when a frame arrived, and how long to wait.

A live source stamps each frame with the time it arrived (the sampler estimates the
camera rate from those stamps), a real-time replay waits for each frame's moment, and a
stream that dropped waits before it reconnects. On the machine's clock all of that, and
which frames a slow reader loses, follows the machine's load: right for a camera, wrong
for a test that must give the same answer on a busy machine. So the sources and the
sampler take their clock as a part, as the loop takes its scheduling clock
(:mod:`hclt_cli.loop.clock`), and a run hands them :data:`SYSTEM_CLOCK` unless told
otherwise.

A clock that is ``modelled`` keeps time that is not the machine's. Frames lost to the
machine's speed cannot be modelled by it, so under such a clock nothing is lost that
way: a live source waits for its reader to take a frame before it hands over the next
(instead of replacing it), and the sampler waits for the loop to take a frame when its
queue is full (instead of dropping the oldest). What the sampler drops is then decided
by the frames' stamps and content alone, as the modelled scheduling clock makes the
loop's schedule a function of the frames alone.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    """Time for live input, in seconds."""

    modelled: bool
    """True when the time is not the machine's: nothing is lost to the machine's speed."""

    def now(self) -> float:
        """The time now (any origin; only differences count). A camera or stream source
        reads it once for each frame it grabs, to stamp it."""
        ...

    def wait(self, stop: threading.Event, seconds: float) -> bool:
        """Wait ``seconds`` (none if not positive) or until ``stop`` is set; True if it is."""
        ...


class SystemClock:
    """The machine's monotonic clock; waits are real."""

    modelled = False

    def now(self) -> float:
        return time.monotonic()

    def wait(self, stop: threading.Event, seconds: float) -> bool:
        return stop.wait(max(seconds, 0.0))


SYSTEM_CLOCK = SystemClock()
"""The clock of every run that is not a test's."""
