"""The layer ``rknn-toolkit2`` blames when a converted model parts from its ONNX.

The toolkit's ``accuracy_analysis`` runs one input through the float model ("golden")
and through the simulator, and writes ``error_analysis.txt``: per layer, the cosine of
the simulator's output against golden over the whole graph so far (*entire*: errors
accumulate) and for that layer alone fed golden inputs (*single*: what the layer itself
adds). The layer with the lowest single cosine is where the conversion loses most — a
fused operator, a quantised activation — and is what the export report names.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hclt_cli.errors import HcltError

_ROW = re.compile(
    r"^\[(?P<op>[^\]]+)\]\s+(?P<name>\S+)\s+(?P<entire>[\d.]+)\s*\|\s*[\d.eE+-]+\s+(?P<single>[\d.]+)\s*\|"
)
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


@dataclass(frozen=True)
class Blame:
    """The layer the toolkit's analysis blames, on one sample."""

    layer: str
    """``[Op] tensor name`` as the toolkit names it."""
    single_cosine: float
    output_cosine: float
    """The entire-graph cosine of the last layer listed (the model's output)."""


def parse_error_analysis(text: str) -> Blame | None:
    """The worst single-layer row of an ``error_analysis.txt``; None without rows."""
    rows = [m for line in _ANSI.sub("", text).splitlines() if (m := _ROW.match(line.strip()))]
    if not rows:
        return None
    worst = min(rows, key=lambda m: float(m["single"]))
    return Blame(f"[{worst['op']}] {worst['name']}", float(worst["single"]), float(rows[-1]["entire"]))


def blamed_layer(rknn: Any, feed: dict[str, np.ndarray], order: list[str], folder: Path) -> Blame | None:
    """Run the toolkit's analysis of ``rknn`` (built, on the simulator) on ``feed``
    (ONNX layout; ``order`` is the graph's input order) and parse it. None when the
    toolkit has no analysis to give (it refused, or wrote no rows)."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for index, name in enumerate(order):
        path = folder / f"input{index}.npy"
        np.save(path, feed[name].astype(np.float32))
        paths.append(str(path))
    try:
        rknn.accuracy_analysis(inputs=paths, output_dir=str(folder / "snapshot"))
    except HcltError:
        return None
    report = folder / "snapshot" / "error_analysis.txt"
    return parse_error_analysis(report.read_text(errors="replace")) if report.is_file() else None
