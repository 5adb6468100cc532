"""Each finished trial, told as it finishes: a Ray Tune callback on the driver.

A search runs for minutes to hours, and Ray Tune writes a trial's results into its own
folder only when it syncs it, often at the end; the command's own line per
finished trial is what shows the search going on. Imported only once Ray runs (it imports
Ray Tune).

Ray Tune keeps its callbacks with the experiment's state; the function told is the
driver's own and not part of that state, so a copy tells nobody."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ray import tune

Finished = Callable[[dict[str, Any], dict[str, Any]], None]
"""Told a finished trial's parameters and what it reported."""


class TrialsFinished(tune.Callback):  # type: ignore[misc]
    def __init__(self, finished: Finished) -> None:
        self._finished: Finished | None = finished

    def on_trial_complete(self, iteration: int, trials: list[Any], trial: Any, **info: Any) -> None:
        result = trial.last_result or {}
        if self._finished is not None and "objective" in result:
            self._finished(dict(trial.config or {}), dict(result))

    def __getstate__(self) -> dict[str, Any]:
        return {}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self._finished = None
