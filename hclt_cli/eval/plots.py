"""Success and precision plots (PNG), drawn the way OTB papers draw them so that they can
be put side by side with published figures: one curve per tracker, the legend ranked
by the score in brackets (AUC for success, precision at 20 px for precision)."""

from __future__ import annotations

from functools import partial
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from hclt_cli.eval.metrics import PRECISION_THRESHOLDS, SUCCESS_THRESHOLDS  # noqa: E402
from hclt_cli.eval.report import TrackerReport  # noqa: E402
from hclt_cli.io.atomic import write_atomic  # noqa: E402

COLOURS = plt.get_cmap("tab10")
"""Ten distinct colours; curves past the tenth are dashed so no two look alike."""


def plot_success_precision(reports: list[TrackerReport], out_dir: Path, title: str, suffix: str = "") -> list[Path]:
    """Write ``success<suffix>.png`` and ``precision<suffix>.png`` into ``out_dir``;
    returns the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for kind in ("success", "precision"):
        fig, ax = plt.subplots(figsize=(6, 4.5), dpi=120)
        ranked = sorted(reports, key=lambda r: -_score(r, kind))
        for i, rep in enumerate(ranked):
            m = rep.metrics.sequence_mean
            colour, linestyle = COLOURS(i % 10), "-" if i < 10 else "--"
            if kind == "success":
                ax.plot(SUCCESS_THRESHOLDS, m.success_curve, label=f"{rep.name} [{m.auc:.3f}]",
                        color=colour, linestyle=linestyle)
            else:
                ax.plot(PRECISION_THRESHOLDS, m.precision_curve, label=f"{rep.name} [{m.precision:.3f}]",
                        color=colour, linestyle=linestyle)
        if kind == "success":
            ax.set(xlabel="Overlap threshold", ylabel="Success rate", xlim=(0, 1), ylim=(0, 1.0),
                   title=f"Success plots of OPE — {title}")
        else:
            ax.set(xlabel="Location error threshold (px)", ylabel="Precision", xlim=(0, 50), ylim=(0, 1.0),
                   title=f"Precision plots of OPE — {title}")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower left" if kind == "success" else "lower right", fontsize=8)
        fig.tight_layout()
        path = out_dir / f"{kind}{suffix}.png"
        write_atomic(path, partial(fig.savefig, format="png"))
        plt.close(fig)
        paths.append(path)
    return paths


def _score(rep: TrackerReport, kind: str) -> float:
    m = rep.metrics.sequence_mean
    return m.auc if kind == "success" else m.precision
