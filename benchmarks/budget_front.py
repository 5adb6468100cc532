"""Accuracy against speed as the RD budget falls: the hybrid beside the two baselines that
spend the same RD calls without the loop.

For each RD, one ``hclt eval --jobs 1`` run (so every tracker sees the same machine) of:

- the RD alone (the speed unit);
- ``hclt:<rd>[rd_budget=B]`` for every budget ``B`` (every RD call counted, all causes);
- ``skip:<rd>[share=B]``: the RD on a share ``B`` of the frames, the last box held between
  (frame skipping);
- ``interleave:<rd>[share=B]``: the same RD frames, KCF between them, no loop.

Then a cached ``--longterm`` pass over the long-term sequences (those with frames where
the target is absent) for the VOT-LT F-score. Reported per tracker: sequence-mean AUC,
long-term F, tracker FPS and its ratio to the RD alone, RD calls per frame, and the
modelled speed-up (the profile's ``[costs]`` charged per call, which does not move with
the machine's load). A table per RD, the hybrid's margin over the better baseline at each
budget, and a plot (``benchmarks/results/budget_front.png``) of AUC and F against the
measured speed-up.

    python benchmarks/budget_front.py [--rds lightfc,vittrack] [--budgets 1,0.5,0.3,0.2,0.1]
        [--results DIR] [--sequences a,b]

Models and data come from ``HCLT_MODEL_DIR`` and ``HCLT_DATA_ROOT``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from hclt_cli.eval.datasets import discover
from hclt_cli.io.json_out import write_json
from hclt_cli.params import load_profile

BUDGETS = (1.0, 0.7, 0.5, 0.4, 0.3, 0.25, 0.2, 0.15, 0.1)
KINDS = ("hclt", "skip", "interleave")


def names(rd: str, budgets: list[float]) -> dict[tuple[str, float], str]:
    """(kind, budget) → tracker name; the RD alone is ("alone", 1.0)."""
    out = {("alone", 1.0): rd}
    for b in budgets:
        out[("hclt", b)] = f"hclt:{rd}[rd_budget={b:g}]"
        out[("skip", b)] = f"skip:{rd}[share={b:g}]"
        out[("interleave", b)] = f"interleave:{rd}[share={b:g}]"
    return out


def evaluate(trackers: list[str], results: Path, sequences: str | None, *, longterm: bool) -> dict[str, Any]:
    """One ``hclt eval --jobs 1`` run; its report."""
    args = [sys.executable, "-m", "hclt_cli", "eval", "--jobs", "1", "--results", str(results), "--no-plots",
            "--trackers", ",".join(trackers)]
    if sequences:
        args += ["--sequences", sequences]
    if longterm:
        args.append("--longterm")
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL)
    return json.loads((results / "otb" / "report.json").read_text())


def modelled_ms(kind: str, budget: float, rd: str, calls: dict[str, float] | None, costs: dict[str, float]) -> float:
    """Per-frame cost at the profile's costs: the hybrid's counted calls plus the loop; a
    baseline's RD share plus, for ``interleave``, the FD between."""
    rd_ms, fd_ms, loop_ms = costs[rd], costs["kcf"], costs.get("loop", 0.0)
    if kind == "alone":
        return rd_ms
    if kind == "hclt" and calls is not None:
        return loop_ms + calls["rd_calls"] * rd_ms + calls["fd_calls"] * fd_ms
    return budget * rd_ms + ((1.0 - budget) * fd_ms if kind == "interleave" else 0.0)


def front(rd: str, budgets: list[float], results: Path, sequences: str | None, lt_sequences: str,
          costs: dict[str, float]) -> list[dict[str, Any]]:
    by_key = names(rd, budgets)
    report = evaluate(list(by_key.values()), results, sequences, longterm=False)
    lt = evaluate(list(by_key.values()), results, lt_sequences, longterm=True)["longterm"]
    base = report["trackers"][rd]
    rows = []
    for (kind, budget), name in by_key.items():
        t = report["trackers"][name]
        calls = t.get("calls_per_frame")
        rd_calls = calls["rd_calls"] if calls else (1.0 if kind == "alone" else budget)
        rows.append({
            "rd": rd, "kind": kind, "budget": budget, "tracker": name,
            "auc": t["sequence_mean"]["auc"], "lt_f": lt[name]["f_score"],
            "fps": t["tracking_fps"], "speedup": t["tracking_fps"] / base["tracking_fps"],
            "modelled_speedup": costs[rd] / modelled_ms(kind, budget, rd, calls, costs),
            "rd_calls": rd_calls, "calls": calls,
            "sequences": {s: v["auc"] for s, v in t["sequences"].items()},
        })
    return rows


def print_front(console: Console, rows: list[dict[str, Any]]) -> None:
    rd = rows[0]["rd"]
    alone = next(r for r in rows if r["kind"] == "alone")
    table = Table(title=f"{rd}: accuracy against speed as the RD budget falls ({alone['fps']:.0f} FPS alone)")
    for col in ("budget", "tracker", "RD calls/frame", "AUC", "ΔAUC", "worst sequence", "LT F", "FPS",
                "speed-up", "modelled"):
        table.add_column(col, justify="left" if col in ("tracker", "worst sequence") else "right")
    for r in sorted(rows, key=lambda r: (-r["budget"], KINDS.index(r["kind"]) if r["kind"] in KINDS else -1)):
        worst = min(r["sequences"], key=lambda s: r["sequences"][s] - alone["sequences"][s])
        delta = r["sequences"][worst] - alone["sequences"][worst]
        table.add_row(f"{r['budget']:g}", r["tracker"], f"{r['rd_calls']:.3f}", f"{r['auc']:.3f}",
                      f"{r['auc'] - alone['auc']:+.3f}", f"{worst} {delta:+.3f}", f"{r['lt_f']:.3f}",
                      f"{r['fps']:.0f}", f"{r['speedup']:.2f}×", f"{r['modelled_speedup']:.2f}×")
    console.print(table)
    margin = Table(title=f"{rd}: the hybrid's AUC over the better baseline at the same budget")
    for col in ("budget", "hclt", "skip", "interleave", "margin"):
        margin.add_column(col, justify="right")
    for b in sorted({r["budget"] for r in rows if r["kind"] == "hclt"}, reverse=True):
        auc = {r["kind"]: r["auc"] for r in rows if r["budget"] == b and r["kind"] in KINDS}
        margin.add_row(f"{b:g}", f"{auc['hclt']:.3f}", f"{auc['skip']:.3f}", f"{auc['interleave']:.3f}",
                       f"{auc['hclt'] - max(auc['skip'], auc['interleave']):+.3f}")
    console.print(margin)


def plot(all_rows: dict[str, list[dict[str, Any]]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(all_rows), figsize=(5.5 * len(all_rows), 8), squeeze=False)
    for col, (rd, rows) in enumerate(all_rows.items()):
        alone = next(r for r in rows if r["kind"] == "alone")
        for row, (key, label) in enumerate((("auc", "sequence-mean AUC"), ("lt_f", "VOT-LT F (long-term sequences)"))):
            ax = axes[row][col]
            for kind, style in (("hclt", "o-"), ("skip", "s--"), ("interleave", "^:")):
                points = sorted((r["speedup"], r[key], r["budget"]) for r in rows if r["kind"] == kind)
                ax.plot([p[0] for p in points], [p[1] for p in points], style, label=kind if kind != "hclt" else
                        f"hclt:{rd}")
                if kind == "hclt":
                    for x, y, b in points:
                        ax.annotate(f"{b:g}", (x, y), textcoords="offset points", xytext=(3, 4), fontsize=7)
            ax.axhline(alone[key], color="gray", lw=0.8)
            ax.plot([1.0], [alone[key]], "k*", markersize=10, label=f"{rd} alone")
            ax.set_xlabel(f"tracker FPS / {rd} alone (measured, one run)")
            ax.set_ylabel(label)
            ax.set_title(f"{rd}: {label}")
            ax.grid(alpha=0.3)
            if row == 0:
                ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rds", default="lightfc,vittrack")
    parser.add_argument("--budgets", default=",".join(f"{b:g}" for b in BUDGETS))
    parser.add_argument("--results", type=Path, default=Path("benchmarks/results/budget_front"))
    parser.add_argument("--sequences", default=None, help="only these sequences (default: all under the data root)")
    parser.add_argument("--json", type=Path, default=Path("benchmarks/results/budget_front.json"))
    parser.add_argument("--plot", type=Path, default=Path("benchmarks/results/budget_front.png"))
    args = parser.parse_args()
    root = Path(os.environ["HCLT_DATA_ROOT"])
    seqs = discover(root)
    if args.sequences:
        seqs = [s for s in seqs if s.name in set(args.sequences.split(","))]
    lt_sequences = ",".join(s.name for s in seqs if any(b is None for b in s.gt))
    budgets = [float(b) for b in args.budgets.split(",")]
    costs = load_profile("pc").costs
    console = Console(width=200)
    console.print(f"{len(seqs)} sequences; long-term F over {lt_sequences}")
    all_rows = {}
    for rd in args.rds.split(","):
        all_rows[rd] = front(rd, budgets, args.results, args.sequences, lt_sequences, costs)
        print_front(console, all_rows[rd])
    write_json(args.json, {"budgets": budgets, "rows": all_rows})
    plot(all_rows, args.plot)
    console.print(f"plot: {args.plot}  json: {args.json}")


if __name__ == "__main__":
    main()
