"""One detector's networks serving several targets.

Every detector keeps two kinds of state: its networks (onnxruntime or RKNN sessions, the
windows and tables made from them), made once in the constructor and only ever read,
and the state of the target it follows (the template, the crop padding colour), which
:meth:`~hclt_cli.detectors.base.Detector.init` rebinds rather than changes in place.
A shallow copy therefore has the same networks and a target of its own: tracking
several targets loads each model once and keeps one set of sessions in memory, and
each target's template stays its own. Sessions are safe to call from several threads
(the recovery search already calls its target's RD from a worker thread).
"""

from __future__ import annotations

import copy
from typing import TypeVar

from hclt_cli.detectors.base import Detector

D = TypeVar("D", bound=Detector)


def twin(detector: D) -> D:
    """A detector for another target over ``detector``'s networks: the same sessions, a
    template of its own (set by its own ``init``)."""
    return copy.copy(detector)
