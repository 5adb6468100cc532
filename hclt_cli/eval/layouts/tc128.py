"""Temple Color 128 (TC128) as published: ``<sequence>/img/0001.jpg``,
``<sequence>/<sequence>_gt.txt`` (one comma-separated x,y,w,h row per frame) and
``<sequence>/<sequence>_frames.txt`` (``first,last``: the frame numbers the rows cover,
which for some sequences is not the whole folder)."""

from __future__ import annotations

from pathlib import Path

from hclt_cli.errors import DatasetError
from hclt_cli.eval.annotations import Benchmark, Sequence, frame_number, list_files, list_images, read_boxes, read_flags

GT_SUFFIX, RANGE_SUFFIX = "_gt.txt", "_frames.txt"


def is_tc128(folder: Path) -> bool:
    return (folder / "img").is_dir() and any(p.name.endswith(GT_SUFFIX) for p in list_files(folder))


def read_tc128(folder: Path, benchmark: Benchmark) -> list[Sequence]:
    name = folder.name
    annotations = [p for p in list_files(folder) if p.name.endswith(GT_SUFFIX)]
    gt_path = next((p for p in annotations if p.name == name + GT_SUFFIX), annotations[0])
    gt = read_boxes(gt_path, name, polygons=False, benchmark=benchmark)
    images = list_images(folder / "img")
    ranges = [p for p in list_files(folder) if p.name.endswith(RANGE_SUFFIX)]
    if ranges:
        values = read_flags(ranges[0], name, 2)
        first, last = int(values[0]), int(values[1])
    else:
        first, last = 1, len(images)
    if last - first + 1 != len(gt):
        raise DatasetError(f"{name}: {len(gt)} rows in {gt_path.name} but frames {first}..{last}")
    by_number = {frame_number(p): p for p in images}
    missing = [n for n in range(first, last + 1) if n not in by_number]
    if missing:
        raise DatasetError(f"{name}: frame {missing[0]} of {first}..{last} is not in {folder / 'img'}")
    frames = tuple(by_number[n] for n in range(first, last + 1))
    return [Sequence(name, "tc128", folder, frames, gt)]
