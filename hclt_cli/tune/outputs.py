"""What ``hclt tune`` leaves behind: every trial's parameters and scores (``trials.csv``
and strict-JSON ``trials.json``), the best parameters as a device profile that
``--device`` accepts (``best.toml``: the base profile with the best trial's values on
top), and accuracy against speed with the Pareto front marked (``pareto.png``), so a
profile can be picked from a picture."""

from __future__ import annotations

import csv
import json
import math
from functools import partial
from pathlib import Path
from typing import Any

from hclt_cli.io.atomic import write_atomic
from hclt_cli.io.json_out import write_json
from hclt_cli.params import Profile

TRIALS_CSV, TRIALS_JSON, BEST_PROFILE, PARETO_PLOT = "trials.csv", "trials.json", "best.toml", "pareto.png"
OUTPUT_NAMES = (TRIALS_CSV, TRIALS_JSON, BEST_PROFILE, PARETO_PLOT)
"""What a search writes into its folder."""


def write_trials(rows: list[dict[str, Any]], names: list[str], folder: Path) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    columns = [*names, "objective", "auc", "lt_f", "fps"]
    csv_path = folder / TRIALS_CSV
    with csv_path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([row["params"].get(n) for n in names] + [f"{row[k]:.6f}" for k in columns[len(names):]])
    json_path = folder / TRIALS_JSON
    write_json(json_path, {"trials": rows})
    return [csv_path, json_path]


def best_trial(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The highest objective; among equals the first in ``rows``' order, so the same
    trials give the same best profile whatever order they finished in. (FPS is not used
    to break ties: it is measured, and would make the choice depend on the machine.)"""
    best = rows[0]
    for row in rows[1:]:
        if row["objective"] > best["objective"]:
            best = row
    return best


def write_profile(base: Profile, rd: str, params: dict[str, Any], path: Path, note: str) -> Path:
    """``base``'s overrides and costs with ``runtime.rd`` and ``params`` on top, as a profile TOML."""
    overrides = {**base.overrides, "runtime.rd": rd, **params}
    groups: dict[str, dict[str, Any]] = {}
    for key, value in overrides.items():
        group, name = key.split(".", 1)
        groups.setdefault(group, {})[name] = value
    lines = [f"description = {json.dumps(note)}", ""]
    for group, values in groups.items():
        lines.append(f"[{group}]")
        lines += [f"{name} = {_toml_value(value)}" for name, value in values.items()]
        lines.append("")
    if base.costs:
        lines.append("[costs]")
        lines += [f"{json.dumps(name)} = {cost!r}" for name, cost in base.costs.items()]
        lines.append("")
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def pareto_front(rows: list[dict[str, Any]], accuracy: str = "auc") -> list[dict[str, Any]]:
    """The trials no other trial beats on both ``accuracy`` and FPS."""
    return [r for r in rows if not any(o[accuracy] >= r[accuracy] and o["fps"] >= r["fps"] and
                                       (o[accuracy] > r[accuracy] or o["fps"] > r["fps"]) for o in rows)]


def plot_pareto(rows: list[dict[str, Any]], path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    front = sorted(pareto_front(rows), key=lambda r: r["fps"])
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.scatter([r["fps"] for r in rows], [r["auc"] for r in rows], s=18, color="0.6", label="trial")
    ax.plot([r["fps"] for r in front], [r["auc"] for r in front], "o-", color="tab:red", label="Pareto front")
    ax.set_xlabel("tracker FPS (measured)")
    ax.set_ylabel("success AUC (sequence mean)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    write_atomic(path, partial(fig.savefig, format="png", dpi=120))
    plt.close(fig)
    return path


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{value!r} has no TOML form here")
    if isinstance(value, (int, float)):
        return repr(value)
    return json.dumps(str(value))
