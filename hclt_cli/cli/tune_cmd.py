"""``hclt tune``: search HCLT's parameters on a set of sequences with Ray Tune
(:mod:`hclt_cli.tune`), and write the trials, the best profile and the Pareto plot."""

from __future__ import annotations

import itertools
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import click
from rich.console import Console
from rich.table import Table

from hclt_cli.cli.options import model_dir_option
from hclt_cli.cli.signals import SIGNAL_EXIT, GracefulStop
from hclt_cli.device.here import runtime_for_here
from hclt_cli.errors import ConfigError, DatasetError, OutputError
from hclt_cli.eval.datasets import BENCHMARKS, find_sequences
from hclt_cli.eval.longterm import scoreable
from hclt_cli.eval.ray_engine import probe, require_ray
from hclt_cli.eval.runner import EvalSetup
from hclt_cli.io.atomic import temp_beside
from hclt_cli.params import load_profile, parse_assignments
from hclt_cli.trackers import HYBRID_PREFIX, TrackerBuilder
from hclt_cli.tune.objective import OBJECTIVES, check_objective, parse_weights
from hclt_cli.tune.outputs import (
    BEST_PROFILE,
    OUTPUT_NAMES,
    PARETO_PLOT,
    TRIALS_CSV,
    best_trial,
    plot_pareto,
    write_profile,
    write_trials,
)
from hclt_cli.tune.search import SEARCHES, run_search, trial_tracker
from hclt_cli.tune.space import SearchSpace, load_space, parse_grid, parse_range


@click.command("tune")
@click.option("--root", type=click.Path(path_type=Path), envvar="HCLT_DATA_ROOT", show_envvar=True, required=True,
              help="Dataset root, as for hclt eval.")
@click.option("--dataset", type=click.Choice(sorted(BENCHMARKS), case_sensitive=False), default="otb",
              show_default=True)
@click.option("--sequences", default=None, help="Only these sequences (comma-separated names).")
@click.option("--rd", required=True, help="The hybrid's RD (the trials are hclt:<rd> at each point).")
@click.option("--device", default="pc", show_default=True, help="Base profile (pc, rk3588, or a .toml path).")
@click.option("--param", "params", multiple=True, metavar="NAME=VALUE", help="A fixed override (repeatable).")
@click.option("--grid", "grids", multiple=True, metavar="NAME=V1,V2,...", help="Values to try (repeatable).")
@click.option("--range", "ranges", multiple=True, metavar="NAME=LOW:HIGH", help="A range to sample (repeatable).")
@click.option("--space", "space_file", type=click.Path(path_type=Path, dir_okay=False), default=None,
              help="A TOML file with [grid] and [range] tables (added to --grid/--range).")
@click.option("--search", type=click.Choice(SEARCHES), default="grid", show_default=True,
              help="grid: every grid point; random: --samples draws; optuna: Optuna's TPE, adaptive.")
@click.option("--samples", type=click.IntRange(min=1), default=1, show_default=True,
              help="Trials for random/optuna; for grid, how often the whole grid is run.")
@click.option("--objective", "goal", type=click.Choice(OBJECTIVES), default="auc", show_default=True,
              help="What is maximised: success AUC, VOT-LT F-score, tracker FPS, or a weighted mix.")
@click.option("--weights", default=None, metavar="auc=W,lt_f=W,fps=W", help="The mix objective's weights.")
@click.option("--out", "out_dir", type=click.Path(path_type=Path, file_okay=False), default=None,
              help="Where trials.csv, trials.json, best.toml and pareto.png go (default tune/<rd>-<time>; a folder "
                   "holding another search's results is refused).")
@click.option("--address", default=None, metavar="HOST:PORT", help="A running Ray cluster (default: a local one).")
@click.option("--jobs", "-j", type=click.IntRange(min=1), default=1, show_default=True,
              help="CPUs of the local Ray instance (without --address): trials run at once.")
@model_dir_option
def tune(root: Path, dataset: str, sequences: str | None, rd: str, device: str, params: tuple[str, ...],
         grids: tuple[str, ...], ranges: tuple[str, ...], space_file: Path | None, search: str, samples: int,
         goal: str, weights: str | None, out_dir: Path | None, address: str | None, jobs: int,
         model_dir: Path | None) -> None:
    """Search HCLT parameters on sequences with Ray Tune (pip install 'hclt[ray]')."""
    console = Console(width=None if sys.stdout.isatty() else 160)
    # Trials run elsewhere (another node, or a trial folder as working directory): every
    # path they read must be absolute.
    root, model_dir = root.resolve(), model_dir.resolve() if model_dir else None
    space = load_space(space_file) if space_file else SearchSpace()
    space.grid.update(parse_grid(g) for g in grids)
    space.ranges.update(parse_range(r) for r in ranges)
    space = space.qualified()
    profile = load_profile(device)
    overrides = {**parse_assignments(params), "recovery.worker": "inline"}
    base = profile.params(overrides)
    space.check(base)
    if search == "optuna" and not space.ranges and not space.grid:
        raise ConfigError("--search optuna needs something to search")
    weight_map = parse_weights(weights)
    check_objective(goal, weight_map)
    builder = TrackerBuilder(model_dir, device, tuple(overrides.items()))
    runtime, _ = runtime_for_here(base)
    builder.check([f"{HYBRID_PREFIX}{rd}"], runtime)  # a bad RD or a missing model fails here, not on a worker
    seqs = find_sequences(root, dataset, sequences)
    if (goal == "lt_f" or weight_map.get("lt_f")) and not scoreable(seqs):
        raise DatasetError("the long-term F needs a sequence whose target shows after its first frame, and none "
                           f"of the {len(seqs)} here does")
    require_ray()
    if address is not None:
        probe(address)
    out_dir = out_dir or Path("tune") / f"{rd}-{time.strftime('%Y%m%d-%H%M%S')}"
    _writable_folder(out_dir)
    setup = EvalSetup(dataset, out_dir, builder, runtime)  # trials write no result files
    console.print(f"[bold]hclt tune[/] hclt:{rd} on {len(seqs)} sequences, {search} search over "
                  f"{', '.join(space.names)}, objective {goal}")
    total = samples * math.prod(len(values) for values in space.grid.values()) if search == "grid" else samples
    done = itertools.count(1)

    def finished(params: dict[str, Any], scores: dict[str, Any]) -> None:
        """One line per finished trial: the search's progress, in a terminal and in a log."""
        setting = ", ".join(f"{k}={v}" for k, v in sorted(params.items()))
        console.print(f"trial {next(done)} of {total} done: objective {float(scores['objective']):.4f}, "
                      f"AUC {float(scores['auc']):.4f}, {float(scores['fps']):.1f} FPS ({setting})", highlight=False)

    # Ray Tune's own bookkeeping (its experiment state, a pickle among it named .json) goes
    # to a folder of its own, removed after the search: the results are hclt's files below.
    # A stopped search's Ray may still write there as it is removed: that must not cost the trials.
    ray_folder = tempfile.TemporaryDirectory(prefix="hclt-tune-", ignore_cleanup_errors=True)
    with GracefulStop() as stopper, ray_folder as ray_storage:
        rows = run_search(space, rd, seqs, setup, search=search, samples=samples, goal=goal, weights=weight_map,
                          storage=Path(ray_storage), address=address, workers=jobs, stop=stopper.event,
                          announce=lambda line: console.print(line, highlight=False), finished=finished)
        stopper.hold()  # what was finished is written whole
    paths = write_trials(rows, space.names, out_dir)
    if rows:
        best = best_trial(rows)
        note = (f"hclt tune: {trial_tracker(rd, best['params'])} on {len(seqs)} sequences of {root}, "
                f"objective {goal} = {best['objective']:.4f} (AUC {best['auc']:.4f})")
        paths.append(write_profile(profile, rd, best["params"], out_dir / BEST_PROFILE, note))
        paths.append(plot_pareto(rows, out_dir / PARETO_PLOT, f"hclt:{rd}, {len(rows)} trials"))
        _print_trials(console, rows, space.names)
    console.print("wrote: " + ", ".join(str(p) for p in paths))
    if stopper.cause is not None:
        Console(stderr=True).print(f"hclt tune: stopped by {stopper.cause} after {len(rows)} finished trials",
                                   highlight=False)
        raise click.exceptions.Exit(SIGNAL_EXIT.get(stopper.cause, 1))


def _writable_folder(folder: Path) -> None:
    """An :class:`OutputError` now, before Ray starts, if ``folder`` cannot be made or
    written, or already holds another search's results (which this one would replace)."""
    earlier = [name for name in OUTPUT_NAMES if (folder / name).exists()]
    if earlier:
        raise OutputError(f"--out {folder} holds another search's results ({', '.join(earlier)}); give another "
                          "folder, or move them away first")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe_file = temp_beside(folder / TRIALS_CSV)
        probe_file.touch()
        probe_file.unlink()
    except OSError as err:
        raise OutputError(f"--out {folder}: {(err.strerror or str(err)).lower()}") from None


def _print_trials(console: Console, rows: list[dict[str, object]], names: list[str]) -> None:
    table = Table(title="Trials, best first")
    for column in (*names, "objective", "AUC", "LT F", "tracker FPS"):
        table.add_column(column, justify="right")
    for row in sorted(rows, key=lambda r: -float(r["objective"])):  # type: ignore[arg-type]
        params = row["params"]
        assert isinstance(params, dict)
        table.add_row(*(str(params.get(n)) for n in names),
                      *(f"{float(row[k]):.4f}" for k in ("objective", "auc", "lt_f")),  # type: ignore[arg-type]
                      f"{float(row['fps']):.1f}")  # type: ignore[arg-type]
    console.print(table)
