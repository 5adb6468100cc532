"""Recovery bench: harder long-term cases made from real sequences, so that the distracted
search can be exercised beyond the few sequences where the target really disappears.

Two operations, chosen per sequence by fixed rules (:class:`BenchRules`, described in
docs/recovery-bench.md):

* **hide**: the target is painted over for a stretch of frames, whose GT becomes
  "absent"; the tracker must say LOST, then re-find the target when it comes back;
* **cut** (the *jump* cases): a stretch of frames is dropped, so that the target jumps
  across the image between two consecutive frames; the GT follows the kept frames.

Kinds of case: ``hide``, ``jump`` (a cut) and ``hide-jump`` (a hide followed at once by a
cut: the target vanishes in one place and comes back in another).

The paint is ``cv2.inpaint`` (Telea) over the GT box grown by a margin. It treats the
region as unknown and fills it from the colours around it, so nothing of the target
survives, and the fill is smooth and continuous with its border: almost no FAST corner
inside is left and there is no texture for the RD to match. A flat median fill would draw
a hard-edged, target-sized rectangle, and a patch from another frame shows seams wherever
the camera moved (docs/recovery-bench.md compares them and lists what is left over).

The output is an ordinary dataset root in OTB layout, ``<out>/<case>/img/`` plus
``groundtruth_rect.txt`` (``NaN,NaN,NaN,NaN`` where the target is absent), so
``hclt eval --root <out>`` runs on it unchanged, and ``<out>/bench.json`` records the
source, the rules, the seed and every frame range, enough to regenerate it. Untouched
frames are byte copies of the source files; painted frames are PNG, so that the only
pixels that differ from the decoded source are the painted ones.
"""

from __future__ import annotations

import glob
import json
import math
import os
import shutil
import zlib
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from hclt_cli.errors import InputError, OutputError
from hclt_cli.eval.datasets import Sequence, discover, read_frame
from hclt_cli.geometry import Box
from hclt_cli.io.json_out import write_json

MANIFEST = "bench.json"
KINDS = ("hide", "jump", "hide-jump")
GT_FILE = "groundtruth_rect.txt"
ABSENT_ROW = "NaN,NaN,NaN,NaN"


@dataclass(frozen=True)
class BenchRules:
    """How cases are cut from a sequence of ``n`` frames; indices are 0-based and the
    init frame 0 is never touched."""

    kinds: tuple[str, ...] = KINDS
    """Which kinds of case to make from each sequence (any of :data:`KINDS`)."""
    hide_frames: int = 30
    """Length of a hide, at most ``n // 4``: longer hides test longer losses."""
    hide_at: float = 0.4
    """A hide starts at the first frame from ``round(hide_at · n)`` on such that the target
    is present just before and throughout it."""
    jump_at: float = 0.6
    """A jump's cut starts at the first frame from ``round(jump_at · n)`` on that follows a
    frame with the target present."""
    cut_min: int = 10
    cut_max: int = 60
    """A cut drops the fewest frames in ``cut_min..cut_max`` that move the target by at
    least ``jump_distance``; when none does, there is no jump case for that sequence."""
    jump_distance: float = 1.5
    """Target-centre displacement across the cut, in diagonals of the target's box before
    it. The Siamese RDs search a square of side ``2·s_z`` around the last position
    (``s_z = sqrt((w + p)(h + p))``, ``p = (w + h)/2``); 1.5 diagonals puts the target's
    centre outside it, for a square box (``2.1·w`` against ``2·w``) as for an upright
    person (Crossing's 18×41 px: 67 px against 58)."""
    min_visible_after: int = 10
    """Frames with the target present that must follow a hide or a cut, so that a
    recovery has something to be scored on."""
    margin: float = 0.2
    margin_px: int = 4
    """The painted region is the GT box grown by ``margin`` of its width and height plus
    ``margin_px`` on each side, so that parts of the target a tight GT box leaves out
    (and JPEG ringing around it) go too."""
    inpaint_radius: int = 5
    """Neighbourhood radius of ``cv2.inpaint``, in pixels."""
    start_window: tuple[float, float] = (0.3, 0.7)
    """With a seed, ``hide_at`` and ``jump_at`` are drawn per sequence uniformly from
    this window instead, to make several different benches from the same sequences."""


@dataclass(frozen=True)
class Operation:
    """One edit of the source, over source frames ``start .. stop - 1``."""

    kind: Literal["hide", "cut"]
    start: int
    stop: int


@dataclass(frozen=True)
class BenchCase:
    """One generated sequence: the source, what was done to it, and where it is."""

    name: str
    source: str
    kind: str
    path: Path
    n_source: int
    operations: tuple[Operation, ...]
    jump_distance: float | None = None
    """Centre displacement across the cut, in target diagonals (None without a cut)."""
    jump_from: int | None = None
    """Source index of the last frame with the target visible before the cut."""

    @property
    def kept(self) -> tuple[int, ...]:
        """The source index of each output frame."""
        cut = {i for op in self.operations if op.kind == "cut" for i in range(op.start, op.stop)}
        return tuple(i for i in range(self.n_source) if i not in cut)

    @property
    def hidden(self) -> frozenset[int]:
        """Source indices whose target is painted over."""
        return frozenset(i for op in self.operations if op.kind == "hide" for i in range(op.start, op.stop))

    def output_gt(self, gt: tuple[Box | None, ...]) -> list[Box | None]:
        """The GT of the output frames: the source's, absent where hidden."""
        hidden = self.hidden
        return [None if i in hidden else gt[i] for i in self.kept]


def make_recovery_bench(source_root: Path, out: Path, sequences: list[str] | None = None, *,
                        dataset: str = "otb", rules: BenchRules = BenchRules(),
                        seed: int | None = None,
                        progress: Callable[[int, int], None] | None = None) -> list[BenchCase]:
    """Make every case the rules allow from ``sequences`` (default: all) below
    ``source_root`` and write them, with ``bench.json``, into ``out``.

    ``out`` must be missing, empty, or an earlier bench (it has ``bench.json``): the case
    folders that bench lists are replaced. The new bench is made in a folder beside
    ``out`` and moved in whole at the end, the manifest last, so its presence means the
    bench is complete, and a run that fails or is stopped part-way leaves ``out`` as it
    was (the work folder of one killed outright goes with the next run). Sequences
    already below ``out`` are never sources; a root that is ``out`` or lies in it is
    refused (an earlier bench given as its own root would be emptied).
    ``progress(done, total)`` is told the sequences made so far, from ``0`` on.
    """
    source_root, out = Path(source_root), Path(out)
    unknown = set(rules.kinds) - set(KINDS)
    if unknown:
        raise InputError(f"unknown bench kinds {', '.join(sorted(unknown))} (known: {', '.join(KINDS)})")
    if not rules.kinds:
        raise InputError(f"no bench kinds given (known: {', '.join(KINDS)})")
    if _inside(source_root, out):
        raise InputError(f"the source root {source_root} lies in --out {out}: the bench would be made from itself; "
                         "give an --out outside the root")
    found = [s for s in discover(source_root, dataset) if not _inside(s.path, out)]
    chosen = _select(found, sequences)
    previous = _previous_cases(out)
    work = _work_folder(out)
    try:
        cases: list[BenchCase] = []
        skipped: dict[str, dict[str, str]] = {}
        for done, seq in enumerate(chosen):
            if progress is not None:
                progress(done, len(chosen))
            planned, reasons = plan_cases(seq, work, rules, seed)
            if reasons:
                skipped[seq.name] = reasons
            for case in planned:
                write_case(case, seq, rules)
            cases.extend(planned)
        if progress is not None:
            progress(len(chosen), len(chosen))
        _move_in(work, out, previous, _manifest(cases, chosen, source_root, dataset, rules, seed, skipped))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return [replace(case, path=out / case.name) for case in cases]


def plan_cases(seq: Sequence, out: Path, rules: BenchRules = BenchRules(),
               seed: int | None = None) -> tuple[list[BenchCase], dict[str, str]]:
    """The cases the rules allow for ``seq`` (none written yet), and for each kind that
    does not fit, why."""
    hide_at, jump_at = _start_fractions(seq.name, rules, seed)
    present = [g is not None and g.is_finite() for g in seq.gt]
    n = len(seq.gt)
    cases, reasons = [], {}
    for kind in rules.kinds:
        ops: list[Operation] = []
        jump_from: int | None = None
        distance: float | None = None
        if kind in ("hide", "hide-jump"):
            hide = _hide_range(present, hide_at, rules)
            if hide is None:
                reasons[kind] = (f"no stretch of {min(rules.hide_frames, n // 4)} frames with the target "
                                 f"present from {hide_at:.0%} on, followed by {rules.min_visible_after} "
                                 "visible frames")
                continue
            ops.append(Operation("hide", *hide))
        if kind in ("jump", "hide-jump"):
            if ops:  # measured from the last frame that showed the target, before the hide
                jump_from, start = ops[0].start - 1, ops[0].stop
            else:
                start = next((s for s in range(max(1, round(jump_at * n)), n) if present[s - 1]), n)
                jump_from = start - 1
            cut = _cut(seq, present, jump_from, start, rules)
            if cut is None:
                reasons[kind] = (f"no cut of {rules.cut_min}..{rules.cut_max} frames at frame {start} "
                                 f"moves the target by {rules.jump_distance} diagonals and leaves "
                                 f"{rules.min_visible_after} visible frames after it")
                continue
            stop, distance = cut
            ops.append(Operation("cut", start, stop))
        name = f"{seq.name}-{kind}"
        cases.append(BenchCase(name, seq.name, kind, out / name, n, tuple(ops), distance, jump_from))
    return cases, reasons


def write_case(case: BenchCase, seq: Sequence, rules: BenchRules = BenchRules()) -> None:
    """Write one case's frames and GT into ``case.path`` (which must not exist)."""
    img = case.path / "img"
    try:
        img.mkdir(parents=True)
    except FileExistsError:
        raise OutputError(f"{case.path} already exists; not overwriting it") from None
    width = max(4, len(str(len(case.kept))))
    hidden = case.hidden
    for k, src in enumerate(case.kept):
        stem = f"{k + 1:0{width}d}"
        frame, box = seq.frames[src], seq.gt[src]
        if src in hidden and box is not None:
            painted = paint_over(read_frame(frame), box, rules)
            ok, data = cv2.imencode(".png", painted)
            if not ok:
                raise OutputError(f"cannot encode {img / stem}.png")
            (img / f"{stem}.png").write_bytes(data.tobytes())
        else:
            shutil.copyfile(frame, img / f"{stem}{frame.suffix.lower()}")
    rows = [ABSENT_ROW if b is None else ",".join(f"{v:.10g}" for v in (b.x, b.y, b.w, b.h))
            for b in case.output_gt(seq.gt)]
    (case.path / GT_FILE).write_text("\n".join(rows) + "\n")


def hidden_region(box: Box, width: int, height: int,
                  rules: BenchRules = BenchRules()) -> tuple[int, int, int, int]:
    """The pixels painted over for ``box``: ``(x1, y1, x2, y2)``, ``x2``/``y2`` exclusive,
    the grown box rounded outwards and clipped to the image."""
    w = box.w * (1 + 2 * rules.margin) + 2 * rules.margin_px
    h = box.h * (1 + 2 * rules.margin) + 2 * rules.margin_px
    x1, y1 = max(0, math.floor(box.cx - w / 2)), max(0, math.floor(box.cy - h / 2))
    x2, y2 = min(width, math.ceil(box.cx + w / 2)), min(height, math.ceil(box.cy + h / 2))
    return x1, y1, max(x1, x2), max(y1, y2)


def paint_over(image: np.ndarray, box: Box, rules: BenchRules = BenchRules()) -> np.ndarray:
    """A copy of ``image`` with :func:`hidden_region` inpainted from its surroundings;
    every other pixel is left exactly as it was."""
    height, width = image.shape[:2]
    x1, y1, x2, y2 = hidden_region(box, width, height, rules)
    result = image.copy()
    if x2 <= x1 or y2 <= y1:
        return result
    # The fill reads only pixels within the radius of the region: inpaint that window.
    pad = rules.inpaint_radius + 1
    wx1, wy1, wx2, wy2 = max(0, x1 - pad), max(0, y1 - pad), min(width, x2 + pad), min(height, y2 + pad)
    window = np.ascontiguousarray(image[wy1:wy2, wx1:wx2])
    mask = np.zeros(window.shape[:2], np.uint8)
    mask[y1 - wy1:y2 - wy1, x1 - wx1:x2 - wx1] = 255
    filled = cv2.inpaint(window, mask, rules.inpaint_radius, cv2.INPAINT_TELEA)
    result[y1:y2, x1:x2] = filled[y1 - wy1:y2 - wy1, x1 - wx1:x2 - wx1]
    return result


def _start_fractions(name: str, rules: BenchRules, seed: int | None) -> tuple[float, float]:
    """``(hide_at, jump_at)``: the rules' values, or with a seed a draw that depends only
    on the seed and the sequence name (not on which other sequences are in the bench)."""
    if seed is None:
        return rules.hide_at, rules.jump_at
    rng = np.random.default_rng([seed, zlib.crc32(name.encode())])
    low, high = rules.start_window
    hide_at, jump_at = rng.uniform(low, high, size=2)
    return float(hide_at), float(jump_at)


def _hide_range(present: list[bool], at: float, rules: BenchRules) -> tuple[int, int] | None:
    n = len(present)
    length = min(rules.hide_frames, n // 4)
    if length < 1:
        return None
    for start in range(max(1, round(at * n)), n - length):
        stop = start + length
        if present[start - 1] and all(present[start:stop]) and sum(present[stop:]) >= rules.min_visible_after:
            return start, stop
    return None


def _cut(seq: Sequence, present: list[bool], before: int, start: int,
         rules: BenchRules) -> tuple[int, float] | None:
    """``(stop, distance)`` of the shortest cut from ``start`` after which the target is
    at least ``jump_distance`` diagonals from where it was in frame ``before``."""
    n = len(present)
    ref = seq.gt[before] if 0 <= before < n else None
    if ref is None or ref.diag <= 0:
        return None
    for length in range(rules.cut_min, rules.cut_max + 1):
        after = start + length
        if after >= n:
            break
        target = seq.gt[after]
        if target is None or sum(present[after:]) < rules.min_visible_after:
            continue
        distance = math.hypot(target.cx - ref.cx, target.cy - ref.cy) / ref.diag
        if distance >= rules.jump_distance:
            return after, distance
    return None


def _manifest(cases: list[BenchCase], sources: list[Sequence], source_root: Path, dataset: str,
              rules: BenchRules, seed: int | None, skipped: dict[str, dict[str, str]]) -> dict[str, Any]:
    by_name = {s.name: s for s in sources}
    return {
        "generator": "hclt_cli.eval.recovery_bench.make_recovery_bench",
        "indices": "0-based frame indices, ranges [start, stop); output file number = index + 1",
        "source_root": str(source_root),
        "dataset": dataset,
        "seed": seed,
        "rules": asdict(rules),
        "fill": "cv2.inpaint INPAINT_TELEA over hidden_region(); painted frames stored as PNG",
        "cases": [_case_entry(c, by_name[c.source], source_root) for c in cases],
        "skipped": skipped,
    }


def _case_entry(case: BenchCase, seq: Sequence, source_root: Path) -> dict[str, Any]:
    out_index = {src: k for k, src in enumerate(case.kept)}
    hidden_out = sorted(out_index[i] for i in case.hidden if i in out_index)
    entry: dict[str, Any] = {
        "name": case.name,
        "source": case.source,
        "source_path": _relative(seq.path, source_root),
        "kind": case.kind,
        "source_frames": case.n_source,
        "frames": len(case.kept),
        "operations": [asdict(op) for op in case.operations],
        "hidden": [list(r) for r in _runs(hidden_out)],
        "jump": None,
    }
    cut = next((op for op in case.operations if op.kind == "cut"), None)
    if cut is not None and case.jump_from is not None:
        entry["jump"] = {"from": out_index[case.jump_from], "to": out_index[cut.stop],
                         "distance_diagonals": round(case.jump_distance or 0.0, 4)}
    return entry


def _runs(indices: list[int]) -> list[tuple[int, int]]:
    """Sorted indices as ``[start, stop)`` runs of consecutive values."""
    runs: list[tuple[int, int]] = []
    for i in indices:
        if runs and runs[-1][1] == i:
            runs[-1] = (runs[-1][0], i + 1)
        else:
            runs.append((i, i + 1))
    return runs


def _select(found: list[Sequence], wanted: list[str] | None) -> list[Sequence]:
    if wanted is None:
        return found
    by_name = {s.name: s for s in found}
    missing = [w for w in wanted if w not in by_name]
    if missing:
        raise InputError(f"no sequence named {', '.join(missing)} under the source root; "
                         f"found: {', '.join(by_name)}")
    return [by_name[w] for w in dict.fromkeys(wanted)]  # a name given twice is one sequence


def _previous_cases(out: Path) -> list[str]:
    """The case folders of the bench ``out`` holds (none if it is missing or empty); an
    :class:`InputError` if it holds anything else. Nothing is removed here."""
    manifest = out / MANIFEST
    if manifest.is_file():
        try:
            names = [c["name"] for c in json.loads(manifest.read_text())["cases"]]
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise InputError(f"{manifest} is not a readable bench manifest ({err}); "
                             f"remove {out} by hand") from None
        return [n for n in names if isinstance(n, str) and (out / n).parent == out]
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError(f"{out} exists and is not a recovery bench (no {MANIFEST}); choose an empty folder")
    return []


def _work_folder(out: Path) -> Path:
    """A new folder beside ``out`` (hidden, named for this process) to make the bench in;
    those a killed run left beside ``out`` are removed first (:func:`_left_by_the_dead`)."""
    work = out.parent / f"{_WORK_PREFIX.format(out.name)}{os.getpid()}"
    for stale in _left_by_the_dead(out):
        shutil.rmtree(stale, ignore_errors=True)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        work.mkdir()
    except OSError as err:
        above = next((p for p in out.parents if p.exists()), None)
        why = (f"{above} is a file, not a folder" if above is not None and not above.is_dir()
               else (err.strerror or str(err)).lower())
        raise OutputError(f"cannot write the bench in {out}: {why}") from None
    return work


_WORK_PREFIX = ".{}.making-"
"""The work folder's name before the process id of the run making it."""


def _left_by_the_dead(out: Path) -> list[Path]:
    """The work folders beside ``out`` of runs that no longer exist: a run ended by
    SIGKILL (or a power cut) has no chance to remove its own. Only on POSIX, where
    ``kill(pid, 0)`` asks whether a process exists without signalling it."""
    if os.name != "posix" or not out.parent.is_dir():
        return []
    prefix = _WORK_PREFIX.format(out.name)
    stale = []
    for folder in out.parent.glob(f"{glob.escape(prefix)}*"):
        pid = folder.name.removeprefix(prefix)
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            stale.append(folder)
        except OSError:  # it exists, and is another user's
            continue
    return stale


def _move_in(work: Path, out: Path, previous: list[str], manifest: dict[str, Any]) -> None:
    """Replace the earlier bench's manifest and cases in ``out`` by the cases made in
    ``work``, the new manifest last."""
    out.mkdir(exist_ok=True)
    (out / MANIFEST).unlink(missing_ok=True)  # from here on ``out`` is no complete bench
    for name in previous:
        shutil.rmtree(out / name, ignore_errors=True)
    for case in sorted(work.iterdir()):
        case.rename(out / case.name)
    write_json(out / MANIFEST, manifest)


def _inside(path: Path, folder: Path) -> bool:
    return path.resolve().is_relative_to(folder.resolve())


def _relative(path: Path, root: Path) -> str:
    try:
        return path.resolve().relative_to(root.resolve()).as_posix()
    except ValueError:
        return str(path)
