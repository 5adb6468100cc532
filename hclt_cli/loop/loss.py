"""The contract between the loop and its recovery: what the loop knew when it declared
LOST, and the search it hands that to. A leaf module, so that the loop and the
recovery both depend on it and not on each other."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from hclt_cli.detectors.base import Frame
from hclt_cli.geometry import Box
from hclt_cli.loop.budget import RDBudget
from hclt_cli.loop.record import FrameRecord

SHRUNK_SEARCH = 0.5
"""The loop's own search while LOST has lost its footing once its box's diagonal is below
this share of the target's at the loss: a target does not halve while it is hidden, so
the RD's boxes have shrunk onto the background, and the search looks at a patch a fraction
of the target's size."""


@dataclass(frozen=True, slots=True)
class LossInfo:
    """What the loop knew when it declared LOST: where the recovery search starts."""

    frame: int
    """The last good frame: the one before the run of bad frames that ended in LOST. The
    loss happened there, ``N_bad`` frames before it was declared; the box of the frame
    that declared it is already the detector's wrong guess."""
    box: Box
    """The box on that frame (its size is the target size at loss)."""
    velocity: tuple[float, float]
    """Smoothed image velocity of the centre on that frame, px/frame."""
    best_quality: float
    """``Q_inst`` on the frame that declared the loss: the recovery's first "best quality
    seen during the loss", which it raises as the loss goes on."""
    frames_since: int = 0
    """Frames from ``frame`` to the frame that declared the loss."""
    template_size: tuple[float, float] | None = None
    """The target size at init (the RD template's), which the global sweep searches with."""
    looks_like_target: Callable[[Frame, Box], bool] | None = None
    """The appearance proof a recovered place must pass besides the RD's confidence
    (:class:`~hclt_cli.loop.quality.AppearanceReference`), frozen at the loss."""
    worth_a_call: Callable[[Frame, Box], bool] | None = None
    """A looser form of the same proof that a candidate place must pass before the RD is
    called on it: a cluster of corners whose box shares little of the target's colours
    is background texture, and an RD call there is one less for the target."""

    def search_shrunk(self, box: Box) -> bool:
        """Whether the loop's own search, at ``box``, has lost its footing (:data:`SHRUNK_SEARCH`)."""
        return box.diag < SHRUNK_SEARCH * self.box.diag


class Recovery(Protocol):
    """A distracted search that runs beside the loop while the target is LOST."""

    def start(self, frame: Frame, loss: LossInfo) -> None: ...

    def step(self, frame: Frame, record: FrameRecord, budget: RDBudget) -> Box | None:
        """Called once per LOST frame, must return quickly; a recovered box in this
        frame's coordinates, or None. ``record`` is this frame's so far: its index, its
        box, ``score``, ``raw_score`` and ``q_inst``. The search may fill its fields of
        :data:`~hclt_cli.loop.record.RECOVERY_COLUMNS`, which the loop takes into the
        frame's record; with a box, ``record.q_cand`` is its quality, which ``Q_t``
        restarts from. Every RD call the search makes is asked of ``budget`` first."""

    def stop(self) -> None: ...

    def close(self) -> None: ...
