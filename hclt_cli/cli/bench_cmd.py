"""``hclt bench``: make the recovery bench (harder long-term cases from real sequences)."""

from __future__ import annotations

import sys
from pathlib import Path

import click
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from hclt_cli.cli.signals import stopped_by_signals
from hclt_cli.eval.datasets import BENCHMARKS
from hclt_cli.eval.recovery_bench import KINDS, BenchRules, make_recovery_bench


@click.group()
def bench() -> None:
    """Benchmarks that hclt generates from real sequences."""


@bench.command("make-recovery")
@click.option("--root", type=click.Path(path_type=Path), envvar="HCLT_DATA_ROOT", show_envvar=True, required=True,
              help="Source dataset root (OTB/VOT layouts).")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Where the bench is written (OTB layout).")
@click.option("--dataset", type=click.Choice(sorted(BENCHMARKS)), default="otb", show_default=True)
@click.option("--sequences", default=None, help="Only these source sequences (comma-separated).")
@click.option("--kinds", default=",".join(KINDS), show_default=True, help="Which cases to make per sequence.")
@click.option("--seed", type=int, default=None, help="Draw the start positions per sequence from this seed.")
def make_recovery(root: Path, out: Path, dataset: str, sequences: str | None, kinds: str, seed: int | None) -> None:
    """Hide the target (inpainted over) and/or cut frames so it jumps, in every sequence
    the rules fit; docs/recovery-bench.md has the rules. Evaluate with
    `hclt eval --root OUT --longterm`."""
    names = [s.strip() for s in sequences.split(",")] if sequences else None
    rules = BenchRules(kinds=tuple(k.strip() for k in kinds.split(",") if k.strip()))
    columns = (TextColumn("sequences made"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    stderr = Console(stderr=True)
    # Off a terminal the transient bar would leave only a blank line before an error's.
    with stopped_by_signals(f"{out} is as it was before"), \
            Progress(*columns, console=stderr, transient=True, disable=not stderr.is_terminal) as bar:
        task = bar.add_task("bench", total=None)

        def progress(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        cases = make_recovery_bench(root, out, names, dataset=dataset, rules=rules, seed=seed, progress=progress)
    table = Table(title=f"recovery bench: {len(cases)} cases in {out}")
    for col in ("case", "source", "kind", "operations"):
        table.add_column(col)
    for case in cases:
        ops = ", ".join(f"{op.kind} {op.start}-{op.stop - 1}" for op in case.operations)
        table.add_row(case.name, case.source, case.kind, ops)
    Console(width=None if sys.stdout.isatty() else 140).print(table)
