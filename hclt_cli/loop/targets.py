"""A frame of several targets, as the multi-target loop gives it and the sinks of a
multi-target run take it (:mod:`hclt_cli.loop.multi`)."""

from __future__ import annotations

from dataclasses import dataclass

from hclt_cli.loop.record import FrameRecord


@dataclass(frozen=True, slots=True)
class FrameTargets:
    """One frame of several targets: each target's record, in target order (target
    ``i + 1`` is ``records[i]``), and the frame's whole tracking time."""

    records: tuple[FrameRecord, ...]
    t_step_ms: float

    @property
    def frame(self) -> int:
        return self.records[0].frame

    @property
    def timestamp(self) -> float:
        """The frame's timestamp, every target's."""
        return self.records[0].timestamp
