"""Long-term plots (PNG), drawn like the paper's figures so they can sit beside them:

* ``longterm_pr.png``: tracking precision against recall per tracker, a dot at the
  maximum-F point, the legend ranked by F (Fig. 11, the VOT-LT plot); grey iso-F lines
  show how far apart two curves really are;
* ``failure_roc.png`` and ``failure_pr.png``: the confidence as a failure detector, ROC
  with its AUC and PR with its average precision (Fig. 16 d and c), with the operating
  point of the paper's ``τ`` marked on each curve.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import partial
from pathlib import Path
from typing import Literal

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from hclt_cli.eval.longterm import LongTermReport
from hclt_cli.io.atomic import write_atomic

ISO_F = (0.2, 0.4, 0.6, 0.8)
LegendCorner = Literal["lower left", "lower right"]


def plot_longterm(reports: Mapping[str, LongTermReport], out_dir: Path, title: str, suffix: str = "") -> list[Path]:
    """Write the three plots for the trackers in ``reports`` (name → report), each
    named with ``suffix`` before ``.png``; returns their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    return [_tracking_pr(reports, out_dir / f"longterm_pr{suffix}.png", title),
            _failure_roc(reports, out_dir / f"failure_roc{suffix}.png", title),
            _failure_pr(reports, out_dir / f"failure_pr{suffix}.png", title)]


def _tracking_pr(reports: Mapping[str, LongTermReport], path: Path, title: str) -> Path:
    fig, ax = plt.subplots(figsize=(6, 4.5), dpi=120)
    recall = np.linspace(0.01, 1, 200)
    for f in ISO_F:
        precision = f * recall / (2 * recall - f)
        keep = (precision > 0) & (precision <= 1) & (2 * recall > f)
        ax.plot(recall[keep], precision[keep], color="0.85", linewidth=0.8, zorder=0)
        ax.annotate(f"F={f:.1f}", (1.0, f / (2 - f)), fontsize=6, color="0.6", ha="right", va="bottom")
    for name, rep in sorted(reports.items(), key=lambda item: -item[1].overall.f_score):
        o = rep.overall
        (line,) = ax.plot(o.recall, o.precision, label=f"{name} [{o.f_score:.3f}]")
        ax.plot([o.re], [o.pr], "o", color=line.get_color())
    ax.set(xlabel="Tracking recall", ylabel="Tracking precision", xlim=(0, 1), ylim=(0, 1.02),
           title=f"Long-term precision/recall — {title}")
    return _finish(fig, ax, path, "lower left")


def _failure_roc(reports: Mapping[str, LongTermReport], path: Path, title: str) -> Path:
    fig, ax = plt.subplots(figsize=(6, 4.5), dpi=120)
    ax.plot([0, 1], [0, 1], color="0.7", linestyle="--", linewidth=0.8, label="chance")
    for name, rep in _ranked(reports, "roc_auc"):
        d = rep.failure
        (line,) = ax.plot(d.fpr, d.tpr, label=f"{name} [{d.roc_auc:.3f}]")
        ax.plot([d.confusion.fpr], [d.confusion.recall], "o", color=line.get_color())
    tau = _tau(reports)
    ax.set(xlabel="False positive rate", ylabel="True positive rate (failures found)",
           xlim=(0, 1), ylim=(0, 1.02),
           title=f"Confidence as failure detector (ROC, dot: τ={tau}) — {title}")
    return _finish(fig, ax, path, "lower right")


def _failure_pr(reports: Mapping[str, LongTermReport], path: Path, title: str) -> Path:
    fig, ax = plt.subplots(figsize=(6, 4.5), dpi=120)
    for name, rep in _ranked(reports, "average_precision"):
        d = rep.failure
        (line,) = ax.plot(d.recall, d.precision, label=f"{name} [AP {d.average_precision:.3f}]")
        ax.plot([d.confusion.recall], [d.confusion.precision], "o", color=line.get_color())
        base_rate = d.n_positive / max(d.n_positive + d.n_negative, 1)
        ax.axhline(base_rate, color=line.get_color(), linestyle=":", linewidth=0.8)
    tau = _tau(reports)
    ax.set(xlabel="Recall (failures found)", ylabel="Precision", xlim=(0, 1), ylim=(0, 1.02),
           title=f"Confidence as failure detector (PR, dot: τ={tau}) — {title}")
    return _finish(fig, ax, path, "lower left")


def _ranked(reports: Mapping[str, LongTermReport], key: str) -> list[tuple[str, LongTermReport]]:
    """Best first; NaN areas (no failure or no success at all) last."""
    def score(item: tuple[str, LongTermReport]) -> float:
        value = getattr(item[1].failure, key)
        return -value if np.isfinite(value) else np.inf
    return sorted(reports.items(), key=score)


def _tau(reports: Mapping[str, LongTermReport]) -> str:
    taus = sorted({rep.failure.confusion.tau for rep in reports.values()})
    return ", ".join(f"{t:g}" for t in taus)


def _finish(fig: plt.Figure, ax: plt.Axes, path: Path, legend: LegendCorner) -> Path:
    ax.grid(alpha=0.3)
    ax.legend(loc=legend, fontsize=8)
    fig.tight_layout()
    write_atomic(path, partial(fig.savefig, format="png"))
    plt.close(fig)
    return path
