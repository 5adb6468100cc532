"""Benchmark sequences on disk: find them, read their ground truth, read their frames.

Folder layouts are recognised by their annotation files. Four are read here:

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

and the published downloads of UAV123 (with UAV20L and UAV123@10fps), TC128, NfS and
TrackingNet by :mod:`hclt_cli.eval.layouts`. DTB70 is published in the OTB layout.

The layout says how to read the files; the *benchmark* (``dataset=``) says what they
mean. ``otb`` applies the OTB-100 quirks table to OTB-layout folders and treats a row with
``w <= 0`` or ``h <= 0`` as "target absent"; ``vot`` takes every coordinate as given;
``uav123``/``uav20l``/``uav123_10fps`` pick a UAV123 download's set and ``nfs``/``nfs240``
an NfS frame rate. A new benchmark is one more :class:`Benchmark` entry, plus a layout
reader if its folders look different.

A frame whose target is absent keeps its place with ``gt = None``: dropping it would
shift every later row onto the wrong image, and long-term sequences need those frames to
check that a tracker reports "lost". Every inconsistency a user can cause (missing root,
unreadable GT, a frame count that disagrees with the GT) is a one-line
:class:`~hclt_cli.errors.DatasetError`: a silently misaligned sequence would give wrong
scores that look fine.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path

from hclt_cli.errors import DatasetError, InputError
from hclt_cli.eval.annotations import (
    Benchmark,
    Layout,
    Sequence,
    frame_number,
    list_files,
    list_images,
    match_counts,
    read_boxes,
    read_flags,
    without,
)
from hclt_cli.eval.layouts.nfs import is_nfs, read_nfs
from hclt_cli.eval.layouts.tc128 import is_tc128, read_tc128
from hclt_cli.eval.layouts.trackingnet import is_trackingnet, read_trackingnet
from hclt_cli.eval.layouts.uav123 import is_uav123, read_uav123
from hclt_cli.eval.otb_quirks import OtbQuirk, otb100_quirk
from hclt_cli.geometry import Box
from hclt_cli.io.images import natural_key, read_frame

__all__ = ["BENCHMARKS", "Sequence", "discover", "find_sequences", "load_sequence", "load_sequences",
           "natural_key", "read_frame", "read_ground_truth", "select_sequences"]

LASOT_FLAGS = ("full_occlusion.txt", "out_of_view.txt")
GOT10K_ABSENCE, GOT10K_COVER = "absence.label", "cover.label"

OTB_ANNOTATION = re.compile(r"^groundtruth_rect(?:\.(\w+))?\.txt$")
VOT_ANNOTATION = "groundtruth.txt"
VOT_TAG_SUFFIXES = frozenset({".tag", ".label"})


def _no_quirk(folder_name: str) -> OtbQuirk | None:
    return None


BENCHMARKS: dict[str, Benchmark] = {
    "otb": Benchmark(nonpositive_size_is_absent=True, otb_quirk=otb100_quirk),
    "lasot": Benchmark(nonpositive_size_is_absent=True, otb_quirk=_no_quirk),
    "got10k": Benchmark(nonpositive_size_is_absent=True, otb_quirk=_no_quirk),
    "vot": Benchmark(nonpositive_size_is_absent=False, otb_quirk=_no_quirk),
    "uav123": Benchmark(nonpositive_size_is_absent=True, otb_quirk=_no_quirk, uav_set="UAV123"),
    "uav20l": Benchmark(nonpositive_size_is_absent=True, otb_quirk=_no_quirk, uav_set="UAV20L"),
    "uav123_10fps": Benchmark(nonpositive_size_is_absent=True, otb_quirk=_no_quirk, uav_set="UAV123_10fps"),
    "dtb70": Benchmark(nonpositive_size_is_absent=True, otb_quirk=_no_quirk),
    "tc128": Benchmark(nonpositive_size_is_absent=True, otb_quirk=_no_quirk),
    "nfs": Benchmark(nonpositive_size_is_absent=True, otb_quirk=_no_quirk, nfs_fps=30),
    "nfs240": Benchmark(nonpositive_size_is_absent=True, otb_quirk=_no_quirk, nfs_fps=240),
    "trackingnet": Benchmark(nonpositive_size_is_absent=True, otb_quirk=_no_quirk),
}


def discover(root: Path, dataset: str = "otb") -> list[Sequence]:
    """Every sequence in the tree below ``root`` (any mix of layouts), sorted by name.

    Names are folder names (``Jogging.1``/``Jogging.2`` for OTB's two-target folders) and
    must be unique below ``root``, because results are stored per sequence name.
    """
    return _discover(root, dataset)


def find_sequences(root: Path, dataset: str, wanted: str | None) -> list[Sequence]:
    """The sequences named in ``wanted`` (``--sequences``: comma-separated, in that order,
    each once) below ``root``, or all of them (:func:`discover`). A sequence folder that
    cannot be read stops the search only where it may hold one that was asked for: one
    broken sequence in a large root does not block an evaluation of the others."""
    if wanted is None:
        return discover(root, dataset)
    names = _wanted_names(wanted)
    broken: dict[str, DatasetError] = {}
    sequences = _discover(root, dataset, set(names), broken)
    missing = [n for n in names if n not in {s.name for s in sequences}]
    if missing and broken:
        # A missing name's own folder (Jogging for Jogging.1) is the one to blame, else the
        # folders that could not be read may hold it (a UAV123 download is one folder).
        own = next((broken[n.split(".")[0]] for n in missing if n.split(".")[0] in broken), None)
        if own is not None:
            raise own
        raise DatasetError(f"no sequence named {', '.join(missing)} among those read below {root}; these "
                           f"folders could not be read: {'; '.join(str(err) for err in broken.values())}")
    return select_sequences(sequences, wanted)


def _discover(root: Path, dataset: str, asked: set[str] | None = None,
              unread: dict[str, DatasetError] | None = None) -> list[Sequence]:
    """:func:`discover`; with ``unread``, a folder that cannot be read and is not named in
    ``asked`` goes into ``unread`` (by its name) with its error, instead of raising it."""
    benchmark = _benchmark(dataset)
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"dataset root {root} is not a directory")
    sequences: list[Sequence] = []
    for folder, layout in _sequence_folders(root):
        try:
            sequences.extend(_LAYOUT_READERS[layout](folder, benchmark))
        except DatasetError as err:
            if unread is None or folder.name in (asked or ()):
                raise
            unread[folder.name] = err
    if not sequences and unread:
        raise next(iter(unread.values()))
    if not sequences:
        raise DatasetError(
            f"no sequence below {root} (looked for groundtruth_rect*.txt + img/ (OTB, DTB70), "
            f"{VOT_ANNOTATION} + frames (LaSOT, GOT-10k, VOT), anno/ + data_seq/ (UAV123), "
            "*_gt.txt + img/ (TC128), 30/ or 240/ (NfS) and anno/ + frames/ (TrackingNet))"
        )
    seen: dict[str, Path] = {}
    for seq in sequences:
        if seq.name in seen:
            raise DatasetError(f"sequence name {seq.name!r} twice: {seen[seq.name]} and {seq.path}")
        seen[seq.name] = seq.path
    return sorted(sequences, key=lambda s: natural_key(s.name))


def select_sequences(sequences: list[Sequence], wanted: str | None) -> list[Sequence]:
    """The sequences named in ``wanted`` (comma-separated, in that order, each once), or all of them."""
    if wanted is None:
        return sequences
    names = _wanted_names(wanted)
    by_name = {s.name: s for s in sequences}
    missing = [n for n in names if n not in by_name]
    if missing:
        raise InputError(f"no sequence named {', '.join(missing)} under the root; found: {', '.join(by_name)}")
    return [by_name[n] for n in names]


def _wanted_names(wanted: str) -> list[str]:
    """The names of ``--sequences``, each once, in their order."""
    names = list(dict.fromkeys(w.strip() for w in wanted.split(",") if w.strip()))
    if not names:
        raise InputError(f"--sequences {wanted!r} names no sequence")
    return names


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
    return read_boxes(path, "ground truth", polygons=True, benchmark=_benchmark("vot"))


def detect_layout(folder: Path) -> Layout | None:
    """The layout of a sequence folder (or of a download that holds many, for UAV123 and
    TrackingNet), told by its annotation files; None otherwise."""
    if any(OTB_ANNOTATION.match(p.name) for p in list_files(folder)):
        return "otb"
    if not (folder / VOT_ANNOTATION).is_file():
        for layout, test in _OTHER_LAYOUTS:
            if test(folder):
                return layout
        return None
    if (folder / "img").is_dir() and any((folder / flags).is_file() for flags in LASOT_FLAGS):
        return "lasot"
    if (folder / GOT10K_ABSENCE).is_file():
        return "got10k"
    return "vot"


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
    frames = list_images(img)
    quirk = benchmark.otb_quirk(folder.name)
    if quirk is not None:
        annotations = list(quirk.annotations)
    else:
        annotations = sorted(
            (p.name for p in list_files(folder) if OTB_ANNOTATION.match(p.name)), key=natural_key
        )
    sequences = []
    for annotation in annotations:
        name = _target_name(folder.name, annotation) if len(annotations) > 1 else folder.name
        gt = read_boxes(folder / annotation, name, polygons=False, benchmark=benchmark)
        if quirk is not None:
            seq_frames, gt = _apply_quirk(name, quirk, frames, gt, annotation)
        else:
            seq_frames = match_counts(name, frames, img, gt, annotation)
        sequences.append(Sequence(name, "otb", folder, seq_frames, gt))
    return sequences


def _read_vot_folder(folder: Path, benchmark: Benchmark) -> list[Sequence]:
    """Frames from ``color/`` (VOT >= 2017) or next to ``groundtruth.txt`` (older VOT,
    VOT-TIR); the ``sequence`` file is not needed."""
    frame_dir = folder / "color"
    images = list_images(frame_dir) if frame_dir.is_dir() else []
    if not images:
        frame_dir, images = folder, list_images(folder)
    name = folder.name
    gt = read_boxes(folder / VOT_ANNOTATION, name, polygons=True, benchmark=benchmark)
    frames = match_counts(name, images, frame_dir, gt, VOT_ANNOTATION)
    return [Sequence(name, "vot", folder, frames, gt, _vot_tags(folder))]


def _read_lasot_folder(folder: Path, benchmark: Benchmark) -> list[Sequence]:
    frames = list_images(folder / "img")
    gt = read_boxes(folder / VOT_ANNOTATION, folder.name, polygons=False, benchmark=benchmark)
    frames_t = match_counts(folder.name, frames, folder / "img", gt, VOT_ANNOTATION)
    absent = [False] * len(gt)
    for flags in LASOT_FLAGS:
        if (folder / flags).is_file():
            values = read_flags(folder / flags, folder.name, len(gt))
            absent = [a or v != 0 for a, v in zip(absent, values, strict=True)]
    return [Sequence(folder.name, "lasot", folder, frames_t, without(gt, absent))]


def _read_got10k_folder(folder: Path, benchmark: Benchmark) -> list[Sequence]:
    frames = list_images(folder)
    gt = read_boxes(folder / VOT_ANNOTATION, folder.name, polygons=False, benchmark=benchmark)
    if len(gt) == 1 and len(frames) > 1:
        raise DatasetError(f"{folder.name}: GOT-10k test sequences carry only the first frame's box "
                           "(their scores come from GOT-10k's evaluation server); evaluate on val")
    frames_t = match_counts(folder.name, frames, folder, gt, VOT_ANNOTATION)
    absent = [v != 0 for v in read_flags(folder / GOT10K_ABSENCE, folder.name, len(gt))]
    if (folder / GOT10K_COVER).is_file():
        covers = read_flags(folder / GOT10K_COVER, folder.name, len(gt))
        absent = [a or c == 0 for a, c in zip(absent, covers, strict=True)]
    return [Sequence(folder.name, "got10k", folder, frames_t, without(gt, absent))]


_LAYOUT_READERS: dict[Layout, Callable[[Path, Benchmark], list[Sequence]]] = {
    "otb": _read_otb_folder,
    "lasot": _read_lasot_folder,
    "got10k": _read_got10k_folder,
    "vot": _read_vot_folder,
    "uav123": read_uav123,
    "tc128": read_tc128,
    "nfs": read_nfs,
    "trackingnet": read_trackingnet,
}

_OTHER_LAYOUTS: tuple[tuple[Layout, Callable[[Path], bool]], ...] = (
    ("uav123", is_uav123),
    ("trackingnet", is_trackingnet),
    ("tc128", is_tc128),
    ("nfs", is_nfs),
)
"""Layouts without a ``groundtruth*.txt``, in the order they are tested."""


def _target_name(folder_name: str, annotation: str) -> str:
    """``Jogging`` + ``groundtruth_rect.2.txt`` -> ``Jogging.2`` (got10k's naming)."""
    match = OTB_ANNOTATION.match(annotation)
    suffix = match.group(1) if match else None
    return f"{folder_name}.{suffix}" if suffix else folder_name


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
        number = frame_number(frame)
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


def _vot_tags(folder: Path) -> tuple[str, ...]:
    """Names of the per-frame tag files with at least one tagged frame, sorted."""
    tags = []
    for path in list_files(folder):
        if path.suffix not in VOT_TAG_SUFFIXES:
            continue
        try:
            values = [float(v) for v in path.read_text(encoding="utf-8-sig").split()]
        except (OSError, UnicodeDecodeError, ValueError) as err:
            raise DatasetError(f"{folder.name}: unreadable tag file {path}: {err}") from None
        if any(values):
            tags.append(path.stem)
    return tuple(sorted(tags))
