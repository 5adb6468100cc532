"""UAV123, UAV20L and UAV123@10fps as published.

A download holds every set side by side::

    UAV123/anno/UAV123/bird1_1.txt        one x,y,w,h row per frame, NaN where absent
    UAV123/anno/UAV20L/bird1.txt
    UAV123/data_seq/UAV123/bird1/000001.jpg

Several UAV123 sequences are pieces of one recorded video (``bird1_1``, ``bird1_2`` and
``bird1_3`` are frames 1–253, 775–1477 and 1573–2437 of ``data_seq/UAV123/bird1``). The
pieces' frame ranges are not in the download but in the benchmark toolkit's
``configSeqs.m`` (one ``struct('name', …, 'path', …, 'startFrame', …, 'endFrame', …)``
per sequence, grouped as ``seqUAV123 = {…}``, ``seqUAV20L``, ``seqUAV123_10fps``), so
that file is read from anywhere below the download's folder. A sequence whose name is a
frame folder and whose rows match its frames needs no range; any other without one is
an error that names the file to add. UAV20L takes its frames from ``data_seq/UAV123``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from hclt_cli.errors import DatasetError
from hclt_cli.eval.annotations import Benchmark, Sequence, frame_number, list_images, match_counts, read_boxes

ANNOTATIONS, FRAMES = "anno", "data_seq"
CONFIG_GLOB = "configSeqs*.m"
FRAME_FOLDER = {"UAV123": "UAV123", "UAV20L": "UAV123", "UAV123_10fps": "UAV123_10fps"}
"""The ``data_seq`` folder each set's frames are in."""

_VARIABLE = re.compile(r"\b(seq\w+)\s*=\s*\{")
_ENTRY = re.compile(
    r"struct\(\s*'name'\s*,\s*'([^']+)'\s*,\s*'path'\s*,\s*'([^']*)'\s*,"
    r"\s*'startFrame'\s*,\s*(\d+)\s*,\s*'endFrame'\s*,\s*(\d+)"
)


@dataclass(frozen=True)
class FrameRange:
    """One sequence's entry in ``configSeqs.m``."""

    folder: str
    """The frame folder below ``data_seq/<set>/`` (the last part of its ``path``)."""
    start: int
    end: int
    """First and last frame number, inclusive, as in the file names."""


def is_uav123(folder: Path) -> bool:
    """A UAV123 download's top folder: ``anno/`` and ``data_seq/`` side by side."""
    return (folder / ANNOTATIONS).is_dir() and (folder / FRAMES).is_dir()


def read_uav123(folder: Path, benchmark: Benchmark) -> list[Sequence]:
    """Every sequence of the benchmark's set (``benchmark.uav_set``) in the download."""
    subset = benchmark.uav_set
    anno_dir = folder / ANNOTATIONS / subset
    if not anno_dir.is_dir():
        sets = sorted(p.name for p in (folder / ANNOTATIONS).iterdir() if p.is_dir())
        raise DatasetError(f"{folder}: no {ANNOTATIONS}/{subset}/ (sets here: {', '.join(sets) or 'none'})")
    ranges = config_ranges(folder, subset)
    frame_root = folder / FRAMES / FRAME_FOLDER.get(subset, subset)
    sequences = []
    for anno in sorted(anno_dir.glob("*.txt")):
        name = anno.stem
        gt = read_boxes(anno, name, polygons=False, benchmark=benchmark)
        entry = ranges.get(name)
        if entry is None:
            if not (frame_root / name).is_dir():
                raise DatasetError(
                    f"{name}: no frame folder {frame_root / name}; its frame range is in the UAV123 "
                    f"toolkit's configSeqs.m, which belongs below {folder}")
            frames = match_counts(name, list_images(frame_root / name), frame_root / name, gt, anno.name)
        else:
            frames = _frames_in_range(name, frame_root / entry.folder, entry, len(gt))
        frame_dir = frame_root / (entry.folder if entry is not None else name)
        sequences.append(Sequence(name, "uav123", frame_dir, frames, gt))
    return sequences


def config_ranges(folder: Path, subset: str) -> dict[str, FrameRange]:
    """The frame ranges of ``subset`` from the ``configSeqs*.m`` files below ``folder``
    (entries of the variable ``seq<subset>``; a file without that variable gives all of
    its entries)."""
    ranges: dict[str, FrameRange] = {}
    for path in sorted(folder.rglob(CONFIG_GLOB)):
        try:
            text = path.read_text(encoding="utf-8", errors="replace")
        except OSError as err:
            raise DatasetError(f"cannot read {path}: {err.strerror or err}") from None
        ranges.update(_parse_config(text, subset))
    return ranges


def _parse_config(text: str, subset: str) -> dict[str, FrameRange]:
    variables = [(m.start(), m.group(1)) for m in _VARIABLE.finditer(text)]
    wanted = f"seq{subset}"
    keep_all = wanted.casefold() not in {name.casefold() for _, name in variables}
    found: dict[str, FrameRange] = {}
    for match in _ENTRY.finditer(text):
        owner = next((name for start, name in reversed(variables) if start < match.start()), "")
        if keep_all or owner.casefold() == wanted.casefold():
            folder = [part for part in re.split(r"[\\/]", match.group(2)) if part][-1]
            found[match.group(1)] = FrameRange(folder, int(match.group(3)), int(match.group(4)))
    return found


def _frames_in_range(name: str, frame_dir: Path, entry: FrameRange, rows: int) -> tuple[Path, ...]:
    """Frames ``entry.start``..``entry.end`` of ``frame_dir`` by their numbers, one per GT row."""
    expected = entry.end - entry.start + 1
    if rows != expected:
        raise DatasetError(f"{name}: {rows} GT rows but configSeqs.m gives frames {entry.start}..{entry.end} "
                           f"({expected})")
    if not frame_dir.is_dir():
        raise DatasetError(f"{name}: no frame folder {frame_dir}")
    by_number = {frame_number(p): p for p in list_images(frame_dir)}
    missing = [n for n in range(entry.start, entry.end + 1) if n not in by_number]
    if missing:
        raise DatasetError(f"{name}: frame {missing[0]} of {entry.start}..{entry.end} is not in {frame_dir}")
    return tuple(by_number[n] for n in range(entry.start, entry.end + 1))
