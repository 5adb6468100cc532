"""TrackingNet as published: split folders ``TRAIN_0`` … ``TRAIN_11`` and ``TEST``, each
with ``anno/<video>.txt`` (one comma-separated x,y,w,h row per frame) and
``frames/<video>/0.jpg, 1.jpg, …``. The ``TEST`` annotations hold only the first
frame's box (its scores come from TrackingNet's evaluation server), so it is refused
with that reason."""

from __future__ import annotations

from pathlib import Path

from hclt_cli.errors import DatasetError
from hclt_cli.eval.annotations import Benchmark, Sequence, list_images, match_counts, read_boxes

ANNOTATIONS, FRAMES = "anno", "frames"


def is_trackingnet(folder: Path) -> bool:
    return (folder / ANNOTATIONS).is_dir() and (folder / FRAMES).is_dir()


def read_trackingnet(folder: Path, benchmark: Benchmark) -> list[Sequence]:
    sequences = []
    for anno in sorted((folder / ANNOTATIONS).glob("*.txt")):
        name = anno.stem
        gt = read_boxes(anno, name, polygons=False, benchmark=benchmark)
        frame_dir = folder / FRAMES / name
        frames = list_images(frame_dir) if frame_dir.is_dir() else []
        if len(gt) == 1 and len(frames) > 1:
            raise DatasetError(f"{name}: TrackingNet {folder.name} sequences carry only the first frame's box "
                               "(their scores come from TrackingNet's evaluation server); evaluate on a TRAIN split")
        sequences.append(Sequence(name, "trackingnet", frame_dir, match_counts(name, frames, frame_dir, gt, anno.name),
                                  gt))
    return sequences
