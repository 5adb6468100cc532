"""The contract of a run's outputs: every processed frame and its record go to each sink,
which is closed once at the end. The video, CSV, MCAP and live-view sinks implement it
and the run loop (:mod:`hclt_cli.pipeline`) feeds it; it lives here, beneath both, so
that neither imports the other for it."""

from __future__ import annotations

from typing import Protocol, TypeVar

import numpy as np

R_in = TypeVar("R_in", contravariant=True)
"""What a sink takes with each frame: a :class:`~hclt_cli.loop.record.FrameRecord`, or
several targets' records together (:class:`~hclt_cli.loop.targets.FrameTargets`)."""


class Sink(Protocol[R_in]):
    """Something that takes every processed frame and its record (video, CSV, MCAP)."""

    name: str

    def write(self, frame: np.ndarray, record: R_in) -> None: ...

    def close(self) -> None: ...
