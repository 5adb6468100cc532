"""The parts every layout reader is made of: the :class:`Sequence` it returns, the
:class:`Benchmark` rules it applies, and readers of box files, per-frame flag files and
frame folders that fail with a one-line :class:`~hclt_cli.errors.DatasetError` on
anything that would misalign a sequence.

A leaf module: the layout readers (:mod:`hclt_cli.eval.datasets` and
:mod:`hclt_cli.eval.layouts`) build on it, and it knows none of them.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from hclt_cli.errors import DatasetError
from hclt_cli.eval.otb_quirks import OtbQuirk
from hclt_cli.geometry import Box
from hclt_cli.io.images import natural_key

Layout = Literal["otb", "lasot", "got10k", "vot", "uav123", "tc128", "nfs", "trackingnet"]

IMAGE_SUFFIXES = frozenset({".jpg", ".jpeg", ".png"})
SEPARATORS = re.compile(r"[,\s]+")
_DIGITS = re.compile(r"(\d+)")


@dataclass(frozen=True)
class Sequence:
    """One target in one video: frames in order and one GT entry per frame.

    ``gt[i] is None`` means the target is absent (occluded or out of view) in frame ``i``;
    such frames are not scored. ``attributes`` are the benchmark's tags for the whole
    sequence when the files say so (VOT ``*.tag``/``*.label`` names with at least one
    tagged frame); OTB folders carry none, so they stay empty.
    """

    name: str
    layout: Layout
    path: Path
    frames: tuple[Path, ...]
    gt: tuple[Box | None, ...]
    attributes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if len(self.frames) != len(self.gt):
            raise ValueError(f"{self.name}: {len(self.frames)} frames, {len(self.gt)} GT rows")

    @property
    def init_box(self) -> Box:
        """The box a one-pass evaluation starts from: the first frame's GT."""
        first = self.gt[0] if self.gt else None
        if first is None:
            raise DatasetError(f"{self.name}: the first frame has no GT box to start from")
        return first


@dataclass(frozen=True)
class Benchmark:
    """What a benchmark's annotation files mean, beyond how they are laid out.

    ``nonpositive_size_is_absent``: the OTB toolkit flags rows with ``w <= 0`` or
    ``h <= 0`` as invalid, and OTB-style files use them for "no target"; VOT files mark
    absence only with NaN (or all zeros), so a degenerate VOT box is kept as given.
    ``otb_quirk``: the irregular-folder table for OTB-layout folders of this benchmark
    (it is the OTB toolkit's table, not part of the layout).
    """

    nonpositive_size_is_absent: bool
    otb_quirk: Callable[[str], OtbQuirk | None]
    uav_set: str = "UAV123"
    """Which of a UAV123 download's sets (``anno/<set>/``) the sequences come from."""
    nfs_fps: int = 30
    """Which of an NfS sequence's two frame rates (its ``30/`` or ``240/`` folder)."""


def read_flags(path: Path, name: str, frames: int) -> list[float]:
    """A per-frame number file (commas or newlines), one value per frame, or an error."""
    try:
        values = [float(v) for v in SEPARATORS.split(path.read_text(encoding="utf-8-sig").strip()) if v]
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise DatasetError(f"{name}: unreadable {path}: {err}") from None
    if len(values) != frames:
        raise DatasetError(f"{name}: {len(values)} values in {path} but {frames} frames")
    return values


def without(gt: tuple[Box | None, ...], absent: list[bool]) -> tuple[Box | None, ...]:
    """``gt`` with the absent frames' boxes taken out (their place kept, as None)."""
    return tuple(None if gone else box for box, gone in zip(gt, absent, strict=True))


def match_counts(
    name: str, frames: list[Path], frame_dir: Path, gt: tuple[Box | None, ...], annotation: str
) -> tuple[Path, ...]:
    """The frames of a regular folder: exactly one per GT row, or an error."""
    if len(frames) != len(gt):
        raise DatasetError(
            f"{name}: {len(frames)} frames in {frame_dir} but {len(gt)} rows in {annotation}"
        )
    return tuple(frames)


def frame_number(frame: Path) -> int | None:
    """The number in a frame's file name (the last run of digits), e.g. 300 for 0300.jpg."""
    runs = _DIGITS.findall(frame.stem)
    return int(runs[-1]) if runs else None


def read_boxes(
    path: Path, name: str, *, polygons: bool, benchmark: Benchmark
) -> tuple[Box | None, ...]:
    """One entry per GT row; trailing empty lines are ignored, inner ones are errors
    (skipping one would shift every later box onto the wrong frame)."""
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()
    except UnicodeDecodeError:
        raise DatasetError(f"{name}: {path} is not a text file of boxes") from None
    except OSError as err:
        raise DatasetError(f"{name}: cannot read {path}: {err.strerror or err}") from None
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise DatasetError(f"{name}: {path} is empty")
    counts = (4, 8) if polygons else (4,)
    expected = " or ".join(str(c) for c in counts)
    boxes = []
    for number, line in enumerate(lines, start=1):
        text = line.strip()
        where = f"{path}:{number}"
        if not text:
            raise DatasetError(f"{where}: empty line inside the ground truth")
        if text[0] in "mM":
            raise DatasetError(f"{where}: segmentation masks (VOT2020+) are not supported")
        try:
            values = [float(v) for v in SEPARATORS.split(text)]
        except ValueError:
            raise DatasetError(f"{where}: not a row of numbers: {text[:60]!r}") from None
        if len(values) not in counts:
            raise DatasetError(f"{where}: {len(values)} values, expected {expected}")
        boxes.append(_row_to_box(values, benchmark.nonpositive_size_is_absent))
    return tuple(boxes)


def _row_to_box(values: list[float], nonpositive_size_is_absent: bool) -> Box | None:
    """``x,y,w,h`` or a 4-corner polygon (-> its axis-aligned min/max box); None when the
    row says "no target": any NaN, all zeros, or (OTB) an empty size."""
    if not all(math.isfinite(v) for v in values) or not any(values):
        return None
    if len(values) == 8:
        xs, ys = values[0::2], values[1::2]
        box = Box.from_xyxy(min(xs), min(ys), max(xs), max(ys))
    else:
        box = Box(*values)
    if nonpositive_size_is_absent and (box.w <= 0 or box.h <= 0):
        return None
    return box


def list_files(folder: Path) -> list[Path]:
    """Regular, non-hidden files of a folder (``._0001.jpg`` macOS debris is skipped)."""
    try:
        entries = list(folder.iterdir())
    except OSError as err:
        raise DatasetError(f"cannot list {folder}: {err.strerror or err}") from None
    return [p for p in entries if not p.name.startswith(".") and p.is_file()]


def list_images(folder: Path) -> list[Path]:
    """JPEG and PNG files (mixed is fine) in natural order."""
    images = [p for p in list_files(folder) if p.suffix.lower() in IMAGE_SUFFIXES]
    return sorted(images, key=lambda p: natural_key(p.name))
