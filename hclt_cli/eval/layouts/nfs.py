"""Need for Speed (NfS) as published: every sequence at two frame rates,
``<sequence>/240/<sequence>/00001.jpg`` with ``<sequence>/240/<sequence>.txt`` and the
same under ``30/``. The benchmark says which rate is read (``nfs``: 30 FPS, ``nfs240``).

A row is a VATIC export: ``id xmin ymin xmax ymax frame lost occluded generated "label"``.
``lost`` 1 means the target is outside the view, so that frame is absent; an occluded
target keeps its box, as in OTB. Some 30 FPS folders carry the 240 FPS annotation, whose
every eighth row is a 30 FPS frame, and some annotations have one row more or fewer than
there are frames; both are read as the benchmark's own toolkits read them (every eighth
row; the shorter of the two), and any larger mismatch is an error.
"""

from __future__ import annotations

import math
from pathlib import Path

from hclt_cli.errors import DatasetError
from hclt_cli.eval.annotations import Benchmark, Sequence, list_images
from hclt_cli.geometry import Box

RATES = ("30", "240")
HIGH_RATE_STEP = 8
"""240 FPS rows per 30 FPS frame."""


def is_nfs(folder: Path) -> bool:
    return any((folder / rate / f"{folder.name}.txt").is_file() for rate in RATES)


def read_nfs(folder: Path, benchmark: Benchmark) -> list[Sequence]:
    name = folder.name
    rate_dir = folder / str(benchmark.nfs_fps)
    anno, frame_dir = rate_dir / f"{name}.txt", rate_dir / name
    if not anno.is_file():
        raise DatasetError(f"{name}: no {benchmark.nfs_fps} FPS annotation {anno}")
    frames = list_images(frame_dir) if frame_dir.is_dir() else []
    if not frames:
        raise DatasetError(f"{name}: no frames in {frame_dir}")
    rows = _rows(anno, name)
    if len(rows) > len(frames) and abs(len(rows) / len(frames) - HIGH_RATE_STEP) < 1:
        rows = rows[::HIGH_RATE_STEP]
    if abs(len(rows) - len(frames)) > 1:
        raise DatasetError(f"{name}: {len(frames)} frames in {frame_dir} but {len(rows)} rows in {anno.name}")
    n = min(len(rows), len(frames))
    gt = tuple(_box(row, benchmark, f"{anno}:{number}") for number, row in rows[:n])
    return [Sequence(name, "nfs", folder, tuple(frames[:n]), gt)]


def _rows(path: Path, name: str) -> list[tuple[int, list[str]]]:
    """The annotation's rows as (line number, fields)."""
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise DatasetError(f"{name}: cannot read {path}: {err}") from None
    rows = [(number, line.split()) for number, line in enumerate(lines, start=1) if line.strip()]
    for number, row in rows:
        if len(row) < 7:
            raise DatasetError(f"{path}:{number}: {len(row)} fields, expected id xmin ymin xmax ymax frame lost …")
    return rows


def _box(row: list[str], benchmark: Benchmark, where: str) -> Box | None:
    """The row's box (None where the target is absent); ``where`` is ``file:line``."""
    try:
        xmin, ymin, xmax, ymax = (float(v) for v in row[1:5])
        lost = int(row[6])
    except ValueError:
        raise DatasetError(f"{where}: not a row of numbers: {' '.join(row)[:60]!r}") from None
    if lost or not all(math.isfinite(v) for v in (xmin, ymin, xmax, ymax)):
        return None
    if benchmark.nonpositive_size_is_absent and (xmax <= xmin or ymax <= ymin):
        return None
    return Box(xmin, ymin, xmax - xmin, ymax - ymin)
