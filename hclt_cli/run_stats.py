"""How a run went, in time: each part of every frame's life (waiting for it, the tracker
step, each sink) and how the run ended. The run loop (:mod:`hclt_cli.pipeline`) fills it;
the FPS report (:mod:`hclt_cli.io.fps_report`) and ``hclt profile``
(:mod:`hclt_cli.device.profiling`) read it. Plain data beneath all three, so the report
does not import the loop that it reports on."""

from __future__ import annotations

from dataclasses import dataclass, field

from hclt_cli.timings import Timings


@dataclass
class RunStats:
    """Per-frame timings of a run (milliseconds, in bounded memory: :class:`Timings`) and
    how it ended; :meth:`keeping_every_value` for a measurement run that needs them all."""

    capture_ms: Timings = field(default_factory=Timings)
    """Time spent waiting for / decoding the next frame."""
    track_ms: Timings = field(default_factory=Timings)
    sink_ms: dict[str, Timings] = field(default_factory=dict)
    frame_ms: Timings = field(default_factory=Timings)
    """Whole frame: capture + track + every sink."""
    wall_s: float = 0.0
    cpu_s: float = 0.0
    """Process CPU time (all threads) over the run."""
    end_reason: str = ""

    @classmethod
    def keeping_every_value(cls) -> RunStats:
        return cls(capture_ms=Timings(keep_all=True), track_ms=Timings(keep_all=True),
                   frame_ms=Timings(keep_all=True))

    @property
    def frames(self) -> int:
        return len(self.track_ms)
