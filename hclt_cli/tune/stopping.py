"""Ending a search early on the command's signal: a Ray Tune stopper that stops every
trial once an event is set. Imported only once Ray runs (it imports Ray Tune).

Ray Tune pickles its stoppers with the experiment's state; the event is the driver's own
and not part of that state, so a copy never stops anything."""

from __future__ import annotations

import threading
from typing import Any

from ray import tune


class StopWhenSet(tune.Stopper):  # type: ignore[misc]
    def __init__(self, event: threading.Event) -> None:
        self._event: threading.Event | None = event

    def __call__(self, trial_id: str, result: dict[str, Any]) -> bool:
        return False

    def stop_all(self) -> bool:
        return self._event is not None and self._event.is_set()

    def __getstate__(self) -> dict[str, Any]:
        return {}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self._event = None
