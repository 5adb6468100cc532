"""``hclt tune``'s search on Ray Tune: one trial per point of the space, each a Ray task
that tracks every sequence with ``hclt:<rd>`` at the trial's parameters and reports its
scores. ``grid`` tries every grid point (ranges sampled once per point), ``random`` draws
``samples`` points, ``optuna`` lets Optuna's TPE choose each next point from the scores
so far (grids become choices). Trials run one per CPU of the cluster (or of a local Ray
instance), each on one thread, with the modelled scheduling clock, so a trial's boxes
do not depend on what else the cluster runs."""

from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from hclt_cli.errors import ClusterError, ConfigError, InputError
from hclt_cli.eval.datasets import Sequence
from hclt_cli.eval.ray_engine import connect
from hclt_cli.eval.runner import EvalSetup
from hclt_cli.trackers import HYBRID_PREFIX
from hclt_cli.tune.objective import objective, score
from hclt_cli.tune.space import SearchSpace

SEARCHES = ("grid", "random", "optuna")


def trial_tracker(rd: str, config: dict[str, Any]) -> str:
    """The trial's tracker as ``hclt eval`` names it: ``hclt:<rd>[name=value,...]``."""
    return f"{HYBRID_PREFIX}{rd}[{','.join(f'{k}={v}' for k, v in sorted(config.items()))}]"


def run_search(space: SearchSpace, rd: str, sequences: list[Sequence], setup: EvalSetup, *, search: str,
               samples: int, goal: str, weights: dict[str, float], storage: Path,
               address: str | None, workers: int, stop: threading.Event,
               announce: Callable[[str], None] = lambda _line: None,
               finished: Callable[[dict[str, Any], dict[str, Any]], None] = lambda _params, _scores: None,
               ) -> list[dict[str, Any]]:
    """Every finished trial's parameters and scores, ordered by their parameters (Ray
    Tune finishes them in whatever order the cluster runs them).

    Setting ``stop`` (the command's Ctrl-C or SIGTERM) ends the search after the trials
    that are done: the running ones are dropped and the rows are those that finished.
    Ray Tune's own Ctrl-C handler is kept out, so that the signal stays the command's.
    ``announce`` gets one line saying where the trials run, ``finished`` each trial's
    parameters and scores as it finishes."""
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")  # with verbose=0: no tables of Ray Tune's own on stdout
    os.environ["TUNE_DISABLE_SIGINT_HANDLER"] = "1"
    with connect(address, workers, announce):
        from ray import tune

        from hclt_cli.tune.progress import TrialsFinished
        from hclt_cli.tune.stopping import StopWhenSet

        setup = replace(setup, runtime=replace(setup.runtime, intra_op_threads=1, opencv_threads=1))

        def trial(config: dict[str, Any]) -> None:
            scores = score(trial_tracker(rd, config), sequences, setup)
            tune.report({"objective": objective(scores, goal, weights), **scores.as_dict()})

        tuner = tune.Tuner(
            tune.with_resources(trial, {"cpu": 1}),
            param_space=_param_space(tune, space, search),
            tune_config=tune.TuneConfig(metric="objective", mode="max", search_alg=_searcher(search),
                                        num_samples=samples, reuse_actors=True),
            run_config=tune.RunConfig(storage_path=str(storage.resolve()), name="trials", verbose=0,
                                      stop=StopWhenSet(stop), callbacks=[TrialsFinished(finished)]),
        )
        if stop.is_set():  # stopped while Ray started: no trial ran
            return []
        # Trials a stop cut short have no scores, which Ray Tune logs as a failure to fetch
        # them; the rows below say which trials finished, and a trial that failed is an error.
        logging.getLogger("ray.tune.analysis.experiment_analysis").setLevel(logging.CRITICAL)
        results = tuner.fit()
        rows = []
        for index in range(len(results)):
            result = results[index]
            metrics = result.metrics or {}
            if stop.is_set() and "objective" not in metrics:
                continue  # stopped before it finished
            if result.error is not None or "objective" not in metrics:
                cause = str(result.error).strip().splitlines()[-1] if result.error else "it reported no scores"
                raise ClusterError(f"a trial failed: {cause}")
            rows.append({"params": dict(result.config or {}),
                         **{k: float(metrics[k]) for k in ("objective", "auc", "lt_f", "fps")}})
        return sorted(rows, key=lambda r: sorted(r["params"].items()))


def _param_space(tune: Any, space: SearchSpace, search: str) -> dict[str, Any]:
    params: dict[str, Any] = {}
    for name, values in space.grid.items():
        params[name] = tune.choice(values) if search != "grid" else tune.grid_search(values)
    for name, (low, high) in space.ranges.items():
        both_int = isinstance(low, int) and isinstance(high, int)
        params[name] = tune.randint(low, high + 1) if both_int else tune.uniform(low, high)
    return params


def _searcher(search: str) -> Any:
    if search not in SEARCHES:
        raise ConfigError(f"--search {search!r}: one of {', '.join(SEARCHES)}")
    if search != "optuna":
        return None  # Ray Tune's default: every grid point, ranges and choices sampled
    try:
        import optuna
        from ray.tune.search.optuna import OptunaSearch
    except ImportError:
        raise InputError("--search optuna needs Optuna: pip install 'hclt[ray]'") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)  # its own log line per study on stderr
    return OptunaSearch()
