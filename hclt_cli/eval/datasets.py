"""Benchmark sequences on disk: find them, read their ground truth, read their frames.

Four folder layouts are recognised, each by its annotation files:

* **OTB**: ``groundtruth_rect.txt`` (or ``groundtruth_rect.<n>.txt``, one per target) next
  to ``img/``; one ``x,y,w,h`` row per frame, separated by commas, tabs or spaces.
* **LaSOT**: ``groundtruth.txt`` next to ``img/`` with ``full_occlusion.txt`` and/or
  ``out_of_view.txt`` (one comma-separated 0/1 flag per frame): a flagged frame is absent.
* **GOT-10k**: ``groundtruth.txt`` next to flat frames with ``absence.label`` (and
  ``cover.label``, the visible share in eighths): a frame with absence 1 or cover 0 is
  absent, as GOT-10k's own toolkit leaves them out. Its ``test`` split has only the first
  frame's box, for its evaluation server, and is refused with that reason.
* **VOT**: ``groundtruth.txt`` next to frames kept flat or under ``color/`` (with or
  without a ``sequence`` file); rows are ``x,y,w,h`` or 8-value polygons.

The layout says how to read the files; the *benchmark* (``dataset=``) says what they
mean. ``otb`` applies the OTB-100 quirks table to OTB-layout folders and treats a row with
``w <= 0`` or ``h <= 0`` as "target absent"; ``vot`` takes every coordinate as given. A
new benchmark (LaSOT, UAV123) is one more :class:`Benchmark` entry, plus a layout reader
if its folders look different.

A frame whose target is absent keeps its place with ``gt = None``: dropping it would
shift every later row onto the wrong image, and long-term sequences need those frames to
check that a tracker reports "lost". Every inconsistency a user can cause (missing root,
unreadable GT, a frame count that disagrees with the GT) is a one-line
:class:`~hclt_cli.errors.DatasetError`: a silently misaligned sequence would give wrong
scores that look fine.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from hclt_cli.errors import DatasetError, InputError
from hclt_cli.eval.otb_quirks import OtbQuirk, otb100_quirk
from hclt_cli.geometry import Box

Layout = Literal["otb", "lasot", "got10k", "vot"]
LASOT_FLAGS = ("full_occlusion.txt", "out_of_view.txt")
GOT10K_ABSENCE, GOT10K_COVER = "absence.label", "cover.label"

IMAGE_SUFFIXES = frozenset({".jpg", ".jpeg", ".png"})
OTB_ANNOTATION = re.compile(r"^groundtruth_rect(?:\.(\w+))?\.txt$")
VOT_ANNOTATION = "groundtruth.txt"
VOT_TAG_SUFFIXES = frozenset({".tag", ".label"})
_SEPARATORS = re.compile(r"[,\s]+")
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
    ``otb_quirk``: the irregular-folder table for OTB-layout folders of this benchmark.
    """

    nonpositive_size_is_absent: bool
    otb_quirk: Callable[[str], OtbQuirk | None]


def _no_quirk(folder_name: str) -> OtbQuirk | None:
    return None


BENCHMARKS: dict[str, Benchmark] = {
    "otb": Benchmark(nonpositive_size_is_absent=True, otb_quirk=otb100_quirk),
    "lasot": Benchmark(nonpositive_size_is_absent=True, otb_quirk=_no_quirk),
    "got10k": Benchmark(nonpositive_size_is_absent=True, otb_quirk=_no_quirk),
    "vot": Benchmark(nonpositive_size_is_absent=False, otb_quirk=_no_quirk),
}


def discover(root: Path, dataset: str = "otb") -> list[Sequence]:
    """Every sequence in the tree below ``root`` (any mix of layouts), sorted by name.

    Names are folder names (``Jogging.1``/``Jogging.2`` for OTB's two-target folders) and
    must be unique below ``root``, because results are stored per sequence name.
    """
    benchmark = _benchmark(dataset)
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"dataset root {root} is not a directory")
    sequences = [
        seq
        for folder, layout in _sequence_folders(root)
        for seq in _LAYOUT_READERS[layout](folder, benchmark)
    ]
    if not sequences:
        raise DatasetError(
            f"no sequence below {root} (looked for groundtruth_rect*.txt + img/ (OTB) and "
            f"{VOT_ANNOTATION} + frames (LaSOT, GOT-10k, VOT))"
        )
    seen: dict[str, Path] = {}
    for seq in sequences:
        if seq.name in seen:
            raise DatasetError(f"sequence name {seq.name!r} twice: {seen[seq.name]} and {seq.path}")
        seen[seq.name] = seq.path
    return sorted(sequences, key=lambda s: natural_key(s.name))


def load_sequences(path: Path, dataset: str = "otb") -> list[Sequence]:
    """Every target of one sequence folder (two for OTB's Jogging and Skating2)."""
    benchmark = _benchmark(dataset)
    path = Path(path)
    if not path.is_dir():
        raise DatasetError(f"sequence folder {path} is not a directory")
    layout = detect_layout(path)
    if layout is None:
        raise DatasetError(
            f"{path} is not a sequence folder (no groundtruth_rect*.txt or {VOT_ANNOTATION})"
        )
    return _LAYOUT_READERS[layout](path, benchmark)


def load_sequence(path: Path, dataset: str = "otb") -> Sequence:
    """The one target of a sequence folder; a two-target folder is an error naming both."""
    sequences = load_sequences(path, dataset)
    if len(sequences) != 1:
        names = ", ".join(s.name for s in sequences)
        raise DatasetError(f"{path} holds {len(sequences)} targets ({names}); use discover()")
    return sequences[0]


def read_ground_truth(path: Path) -> tuple[Box | None, ...]:
    """Every row of an OTB or VOT ground-truth file (``x,y,w,h`` or 8-value polygons →
    their axis-aligned box; None for absent rows), e.g. for ``hclt track --init-from``."""
    return _read_boxes(path, path.name, polygons=True, benchmark=_benchmark("vot"))


def read_frame(path: Path) -> np.ndarray:
    """A frame as BGR uint8 ``H×W×3``, whatever the file stores.

    Decoded with ``IMREAD_UNCHANGED`` so that a JPEG's EXIF orientation is *not* applied:
    benchmarks annotate the pixels as stored. Grayscale (thermal IR) is replicated to three
    channels, alpha is dropped, and 16-bit images are scaled by a fixed 255/65535: a
    per-frame contrast stretch would make brightness jump between frames, which a tracker's
    appearance model would take for change.
    """
    path = Path(path)
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as err:
        raise DatasetError(f"cannot read frame {path}: {err.strerror or err}") from None
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise DatasetError(f"cannot decode frame {path} (not a JPEG/PNG image OpenCV can read)")
    return _to_bgr8(image, path)


def detect_layout(folder: Path) -> Layout | None:
    """The layout of a sequence folder, told by its ground-truth file; None otherwise."""
    if any(OTB_ANNOTATION.match(p.name) for p in _files(folder)):
        return "otb"
    if not (folder / VOT_ANNOTATION).is_file():
        return None
    if (folder / "img").is_dir() and any((folder / flags).is_file() for flags in LASOT_FLAGS):
        return "lasot"
    if (folder / GOT10K_ABSENCE).is_file():
        return "got10k"
    return "vot"


def natural_key(name: str) -> tuple[str | int, ...]:
    """Sort key that orders ``2.jpg`` before ``10.jpg`` and ignores case."""
    return tuple(int(p) if p.isdigit() else p.casefold() for p in _DIGITS.split(name))


def _benchmark(dataset: str) -> Benchmark:
    try:
        return BENCHMARKS[dataset]
    except KeyError:
        known = ", ".join(BENCHMARKS)
        raise InputError(f"unknown dataset {dataset!r} (known: {known})") from None


def _sequence_folders(root: Path) -> list[tuple[Path, Layout]]:
    """Folders below ``root`` holding a sequence; a sequence's own subfolders are not
    searched. Symlinked folders are followed (pysot-style copies use them), once each."""
    found: list[tuple[Path, Layout]] = []
    visited: set[str] = set()
    for dirpath, dirnames, _ in os.walk(root, followlinks=True):
        real = os.path.realpath(dirpath)
        if real in visited:
            dirnames.clear()
            continue
        visited.add(real)
        layout = detect_layout(Path(dirpath))
        if layout is not None:
            found.append((Path(dirpath), layout))
            dirnames.clear()
        else:
            dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
    return found


def _read_otb_folder(folder: Path, benchmark: Benchmark) -> list[Sequence]:
    """One sequence per annotation file: the quirks table's list for an irregular
    OTB-100 folder, otherwise every ``groundtruth_rect*.txt`` present."""
    img = folder / "img"
    if not img.is_dir():
        raise DatasetError(f"{folder}: OTB ground truth but no img/ folder")
    frames = _images(img)
    quirk = benchmark.otb_quirk(folder.name)
    if quirk is not None:
        annotations = list(quirk.annotations)
    else:
        annotations = sorted(
            (p.name for p in _files(folder) if OTB_ANNOTATION.match(p.name)), key=natural_key
        )
    sequences = []
    for annotation in annotations:
        name = _target_name(folder.name, annotation) if len(annotations) > 1 else folder.name
        gt = _read_boxes(folder / annotation, name, polygons=False, benchmark=benchmark)
        if quirk is not None:
            seq_frames, gt = _apply_quirk(name, quirk, frames, gt, annotation)
        else:
            seq_frames = _match_counts(name, frames, img, gt, annotation)
        sequences.append(Sequence(name, "otb", folder, seq_frames, gt))
    return sequences


def _read_vot_folder(folder: Path, benchmark: Benchmark) -> list[Sequence]:
    """Frames from ``color/`` (VOT >= 2017) or next to ``groundtruth.txt`` (older VOT,
    VOT-TIR); the ``sequence`` file is not needed."""
    frame_dir = folder / "color"
    images = _images(frame_dir) if frame_dir.is_dir() else []
    if not images:
        frame_dir, images = folder, _images(folder)
    name = folder.name
    gt = _read_boxes(folder / VOT_ANNOTATION, name, polygons=True, benchmark=benchmark)
    frames = _match_counts(name, images, frame_dir, gt, VOT_ANNOTATION)
    return [Sequence(name, "vot", folder, frames, gt, _vot_tags(folder))]


def _read_lasot_folder(folder: Path, benchmark: Benchmark) -> list[Sequence]:
    frames = _images(folder / "img")
    gt = _read_boxes(folder / VOT_ANNOTATION, folder.name, polygons=False, benchmark=benchmark)
    frames_t = _match_counts(folder.name, frames, folder / "img", gt, VOT_ANNOTATION)
    absent = [False] * len(gt)
    for flags in LASOT_FLAGS:
        if (folder / flags).is_file():
            values = _flags(folder / flags, folder.name, len(gt))
            absent = [a or v != 0 for a, v in zip(absent, values, strict=True)]
    return [Sequence(folder.name, "lasot", folder, frames_t, _without(gt, absent))]


def _read_got10k_folder(folder: Path, benchmark: Benchmark) -> list[Sequence]:
    frames = _images(folder)
    gt = _read_boxes(folder / VOT_ANNOTATION, folder.name, polygons=False, benchmark=benchmark)
    if len(gt) == 1 and len(frames) > 1:
        raise DatasetError(f"{folder.name}: GOT-10k test sequences carry only the first frame's box "
                           "(their scores come from GOT-10k's evaluation server); evaluate on val")
    frames_t = _match_counts(folder.name, frames, folder, gt, VOT_ANNOTATION)
    absent = [v != 0 for v in _flags(folder / GOT10K_ABSENCE, folder.name, len(gt))]
    if (folder / GOT10K_COVER).is_file():
        covers = _flags(folder / GOT10K_COVER, folder.name, len(gt))
        absent = [a or c == 0 for a, c in zip(absent, covers, strict=True)]
    return [Sequence(folder.name, "got10k", folder, frames_t, _without(gt, absent))]


def _flags(path: Path, name: str, frames: int) -> list[float]:
    """A per-frame number file (commas or newlines), one value per frame, or an error."""
    try:
        values = [float(v) for v in _SEPARATORS.split(path.read_text(encoding="utf-8-sig").strip()) if v]
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise DatasetError(f"{name}: unreadable {path}: {err}") from None
    if len(values) != frames:
        raise DatasetError(f"{name}: {len(values)} values in {path} but {frames} frames")
    return values


def _without(gt: tuple[Box | None, ...], absent: list[bool]) -> tuple[Box | None, ...]:
    """``gt`` with the absent frames' boxes taken out (their place kept, as None)."""
    return tuple(None if gone else box for box, gone in zip(gt, absent, strict=True))


_LAYOUT_READERS: dict[Layout, Callable[[Path, Benchmark], list[Sequence]]] = {
    "otb": _read_otb_folder,
    "lasot": _read_lasot_folder,
    "got10k": _read_got10k_folder,
    "vot": _read_vot_folder,
}


def _target_name(folder_name: str, annotation: str) -> str:
    """``Jogging`` + ``groundtruth_rect.2.txt`` -> ``Jogging.2`` (got10k's naming)."""
    match = OTB_ANNOTATION.match(annotation)
    suffix = match.group(1) if match else None
    return f"{folder_name}.{suffix}" if suffix else folder_name


def _match_counts(
    name: str, frames: list[Path], frame_dir: Path, gt: tuple[Box | None, ...], annotation: str
) -> tuple[Path, ...]:
    """The frames of a regular folder: exactly one per GT row, or an error."""
    if len(frames) != len(gt):
        raise DatasetError(
            f"{name}: {len(frames)} frames in {frame_dir} but {len(gt)} rows in {annotation}"
        )
    return tuple(frames)


def _apply_quirk(
    name: str, quirk: OtbQuirk, frames: list[Path], gt: tuple[Box | None, ...], annotation: str
) -> tuple[tuple[Path, ...], tuple[Box | None, ...]]:
    """Frames ``quirk.start``..``quirk.end`` matched by number, minus ``init_omit``."""
    expected = quirk.end - quirk.start + 1
    span = f"{quirk.frame_name(quirk.start)}..{quirk.frame_name(quirk.end)}"
    if len(gt) != expected:
        raise DatasetError(
            f"{name}: {len(gt)} rows in {annotation}, but the OTB-100 table expects {expected} "
            f"for frames {span} ({quirk.note})"
        )
    by_number: dict[int, Path] = {}
    for frame in frames:
        number = _frame_number(frame)
        if number is None or not quirk.start <= number <= quirk.end:
            continue
        if number in by_number:
            other = by_number[number]
            raise DatasetError(f"{name}: two files for frame {number}: {other}, {frame}")
        by_number[number] = frame
    if len(by_number) != expected:
        missing = next(n for n in range(quirk.start, quirk.end + 1) if n not in by_number)
        raise DatasetError(
            f"{name}: {len(by_number)} frames in {span} but {len(gt)} rows in {annotation}; "
            f"first missing: {quirk.frame_name(missing)} ({quirk.note})"
        )
    ordered = tuple(by_number[n] for n in range(quirk.start, quirk.end + 1))
    return ordered[quirk.init_omit :], gt[quirk.init_omit :]


def _frame_number(frame: Path) -> int | None:
    """The number in a frame's file name (the last run of digits), e.g. 300 for 0300.jpg."""
    runs = _DIGITS.findall(frame.stem)
    return int(runs[-1]) if runs else None


def _read_boxes(
    path: Path, name: str, *, polygons: bool, benchmark: Benchmark
) -> tuple[Box | None, ...]:
    """One entry per GT row; trailing empty lines are ignored, inner ones are errors
    (skipping one would shift every later box onto the wrong frame)."""
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()
    except (OSError, UnicodeDecodeError) as err:
        reason = err.strerror if isinstance(err, OSError) and err.strerror else err
        raise DatasetError(f"{name}: cannot read {path}: {reason}") from None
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
            values = [float(v) for v in _SEPARATORS.split(text)]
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


def _vot_tags(folder: Path) -> tuple[str, ...]:
    """Names of the per-frame tag files with at least one tagged frame, sorted."""
    tags = []
    for path in _files(folder):
        if path.suffix not in VOT_TAG_SUFFIXES:
            continue
        try:
            values = [float(v) for v in path.read_text(encoding="utf-8-sig").split()]
        except (OSError, UnicodeDecodeError, ValueError) as err:
            raise DatasetError(f"{folder.name}: unreadable tag file {path}: {err}") from None
        if any(values):
            tags.append(path.stem)
    return tuple(sorted(tags))


def _files(folder: Path) -> list[Path]:
    """Regular, non-hidden files of a folder (``._0001.jpg`` macOS debris is skipped)."""
    try:
        entries = list(folder.iterdir())
    except OSError as err:
        raise DatasetError(f"cannot list {folder}: {err.strerror or err}") from None
    return [p for p in entries if not p.name.startswith(".") and p.is_file()]


def _images(folder: Path) -> list[Path]:
    """JPEG and PNG files (mixed is fine) in natural order."""
    images = [p for p in _files(folder) if p.suffix.lower() in IMAGE_SUFFIXES]
    return sorted(images, key=lambda p: natural_key(p.name))


def _to_bgr8(image: np.ndarray, path: Path) -> np.ndarray:
    if image.dtype == np.uint16:
        image = cv2.convertScaleAbs(image, alpha=255.0 / 65535.0)
    elif image.dtype != np.uint8:
        raise DatasetError(f"frame {path}: unsupported pixel type {image.dtype}")
    channels = 1 if image.ndim == 2 else image.shape[2]
    if channels == 1:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if channels == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    if channels == 3:
        return np.ascontiguousarray(image)
    raise DatasetError(f"frame {path}: unsupported channel count {channels}")
