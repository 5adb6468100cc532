"""How long ``hclt`` takes to answer before any tracking: ``hclt --version``, ``hclt
--help`` and a command's ``--help``, each started as a user starts it (a new Python
process running the installed entry point), median and spread of ``--runs`` runs.

    python benchmarks/cli_startup.py [--runs 5]

The commands load their modules only when they run, so these need none of onnxruntime,
OpenCV or onnx; ``hclt track --help`` does import the track command's module.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

from rich.console import Console
from rich.table import Table

CASES = (("hclt --version", ["--version"]), ("hclt --help", ["--help"]), ("hclt track --help", ["track", "--help"]))


def wall_times(args: list[str], runs: int) -> list[float]:
    """Seconds from start to exit of ``python -m hclt_cli ARGS``, ``runs`` times."""
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "hclt_cli", *args], capture_output=True, check=True)
        times.append(time.perf_counter() - start)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    wall_times(["--version"], 1)  # warm the file cache once
    python = []
    for _ in range(args.runs):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], check=True)
        python.append(time.perf_counter() - start)
    table = Table(title=f"Start-up wall time, {args.runs} runs each (s)")
    for column in ("command", "median", "min", "max"):
        table.add_column(column, justify="left" if column == "command" else "right")
    table.add_row("python -c pass (the interpreter alone)", *(f"{v:.3f}" for v in
                  (statistics.median(python), min(python), max(python))))
    for label, case in CASES:
        times = wall_times(case, args.runs)
        table.add_row(label, *(f"{v:.3f}" for v in (statistics.median(times), min(times), max(times))))
    Console().print(table)


if __name__ == "__main__":
    main()
