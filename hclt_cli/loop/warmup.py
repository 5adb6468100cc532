"""Detector warm-up at init: timed RD and FD calls that inform the first schedule.

The switch chooses RD or FD from the detectors' step times, and has seen none at init;
a modelled clock without a cost for a detector freezes the one measured here. The first
call of each detector pays for its inference session's warm-up and would make it look
slower than it is, so it is not timed; the median of the next calls counts.
"""

from __future__ import annotations

import time

from hclt_cli.detectors.base import Detector, Frame
from hclt_cli.geometry import Box
from hclt_cli.loop.clock import Clock
from hclt_cli.loop.switching import Choice, Switch

SEED_CALLS = 3
"""Timed calls of each detector at init (after one untimed warm-up call)."""


def warm_up(rd: Detector, fd: Detector, frame: Frame, box: Box, clock: Clock, switch: Switch) -> None:
    """Call the RD, then the FD, at ``box`` once untimed and :data:`SEED_CALLS` times
    timed: every timed call seeds ``clock``, and ``switch`` observes each detector's
    median as one step of it."""
    for choice, detector in ((Choice.RD, rd), (Choice.FD, fd)):
        detector.detect(frame, box.center, box.size)
        times = []
        for _ in range(SEED_CALLS):
            t = time.perf_counter()
            detector.detect(frame, box.center, box.size)
            times.append(time.perf_counter() - t)
            clock.seed(choice, times[-1])
        rd_calls, fd_calls = (1, 0) if choice is Choice.RD else (0, 1)
        switch.observe(rd_calls, clock.step_seconds(rd_calls, fd_calls, sorted(times)[len(times) // 2]))
