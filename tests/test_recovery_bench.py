"""Recovery bench: the rules' frame ranges on fabricated sequences, the files written,
determinism, and the paint on a real sequence."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from strict_json import load_strict

from hclt_cli.errors import InputError
from hclt_cli.eval.datasets import discover, load_sequence, read_frame
from hclt_cli.eval.recovery_bench import (
    MANIFEST,
    BenchRules,
    Operation,
    hidden_region,
    make_recovery_bench,
    paint_over,
    plan_cases,
)
from hclt_cli.geometry import Box

SIZE = 8
DIAG = math.hypot(SIZE, SIZE)


def _fabricate(root: Path, name: str, n: int = 80, speed: float = 1.0,
               absent: range = range(0)) -> Path:
    """An OTB folder: a smooth random background and an 8x8 checkerboard moving right by
    ``speed`` px per frame, absent (not drawn, NaN GT) on the frames in ``absent``."""
    folder = root / name
    (folder / "img").mkdir(parents=True)
    rng = np.random.default_rng(len(name))
    background = cv2.resize(rng.integers(0, 255, (8, 16, 3), dtype=np.uint8), (128, 64),
                            interpolation=cv2.INTER_CUBIC)
    board = (np.indices((SIZE, SIZE)).sum(axis=0) // 2 % 2 * 255).astype(np.uint8)
    rows = []
    for k in range(n):
        image = background.copy()
        x = 10 + round(k * speed)
        if k in absent:
            rows.append("NaN,NaN,NaN,NaN")
        else:
            image[20:20 + SIZE, x:x + SIZE] = board[:, :, None]
            rows.append(f"{x},20,{SIZE},{SIZE}")
        cv2.imwrite(str(folder / "img" / f"{k + 1:04d}.jpg"), image)
    (folder / "groundtruth_rect.txt").write_text("\n".join(rows) + "\n")
    return folder


def _roughness(image: np.ndarray, box: Box) -> float:
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    region = (slice(int(box.y), int(box.y + box.h)), slice(int(box.x), int(box.x + box.w)))
    return float(np.abs(cv2.Laplacian(gray, cv2.CV_64F))[region].mean())


def _plan(folder: Path, rules: BenchRules | None = None):  # type: ignore[no-untyped-def]
    return plan_cases(load_sequence(folder), folder.parent / "out", rules or BenchRules())


def test_rules_pin_the_frame_ranges(tmp_path: Path) -> None:
    # n = 80, target present throughout, moving 1 px/frame (diagonal 11.31 px, so a jump
    # needs 1.5 * 11.31 = 16.97 px).
    # hide: 80 // 4 = 20 frames from round(0.4 * 80) = 32 -> frames 32..51.
    # jump: cut from round(0.6 * 80) = 48, measured from frame 47: a cut of c frames
    #       moves the target c + 1 px, so c = 16 (17 px, 1.503 diag) -> frames 48..63 cut;
    #       16 visible frames follow.
    # hide-jump: the same hide, then a cut from 52 measured from frame 31: 10 frames
    #       already move it 31 px -> frames 52..61 cut.
    cases, reasons = _plan(_fabricate(tmp_path, "walk"))
    assert reasons == {}
    by_kind = {c.kind: c for c in cases}
    assert [c.name for c in cases] == ["walk-hide", "walk-jump", "walk-hide-jump"]
    assert by_kind["hide"].operations == (Operation("hide", 32, 52),)
    assert by_kind["jump"].operations == (Operation("cut", 48, 64),)
    assert by_kind["jump"].jump_from == 47
    assert by_kind["jump"].jump_distance == pytest.approx(17 / DIAG)
    assert by_kind["hide-jump"].operations == (Operation("hide", 32, 52), Operation("cut", 52, 62))
    assert by_kind["hide-jump"].jump_from == 31
    assert by_kind["hide-jump"].jump_distance == pytest.approx(31 / DIAG)
    jump = by_kind["jump"]
    assert jump.kept == tuple(range(48)) + tuple(range(64, 80))
    assert by_kind["hide-jump"].hidden == frozenset(range(32, 52))


def test_a_hide_starts_after_a_natural_absence(tmp_path: Path) -> None:
    # Absent on 30..35: starts 32..36 follow an absent frame; 37 follows a visible one and
    # 37..56 are present.
    cases, _ = _plan(_fabricate(tmp_path, "gap", absent=range(30, 36)), BenchRules(kinds=("hide",)))
    assert cases[0].operations == (Operation("hide", 37, 57),)


def test_no_case_when_the_rules_do_not_fit(tmp_path: Path) -> None:
    # A still target never jumps; a 12-frame sequence has no room after a hide.
    cases, reasons = _plan(_fabricate(tmp_path, "still", speed=0.0))
    assert [c.kind for c in cases] == ["hide"]
    assert set(reasons) == {"jump", "hide-jump"}
    cases, reasons = _plan(_fabricate(tmp_path, "short", n=12))
    assert cases == [] and set(reasons) == {"hide", "jump", "hide-jump"}


def test_the_bench_files(tmp_path: Path) -> None:
    source = tmp_path / "src"
    _fabricate(source, "walk")
    out = tmp_path / "bench"
    cases = make_recovery_bench(source, out)
    assert [c.path for c in cases] == [out / "walk-hide", out / "walk-jump", out / "walk-hide-jump"]
    src = load_sequence(source / "walk")
    by_name = {s.name: s for s in discover(out)}  # what `hclt eval --root out` reads
    assert set(by_name) == {"walk-hide", "walk-jump", "walk-hide-jump"}

    hide = by_name["walk-hide"]
    assert len(hide.frames) == 80
    assert [k for k, g in enumerate(hide.gt) if g is None] == list(range(32, 52))
    assert [f.suffix for f in hide.frames[31:53]] == [".jpg"] + [".png"] * 20 + [".jpg"]
    assert hide.frames[32].name == "0033.png"
    rows = (out / "walk-hide" / "groundtruth_rect.txt").read_text().splitlines()
    assert rows[32] == "NaN,NaN,NaN,NaN" and rows[31] == "41,20,8,8"
    assert hide.frames[0].read_bytes() == src.frames[0].read_bytes()

    jump = by_name["walk-jump"]
    assert len(jump.frames) == 64
    assert all(g is not None for g in jump.gt)
    kept = list(range(48)) + list(range(64, 80))
    assert list(jump.gt) == [src.gt[i] for i in kept]
    assert jump.frames[48].read_bytes() == src.frames[64].read_bytes()  # the jump

    manifest = load_strict(out / MANIFEST)
    assert manifest["seed"] is None and manifest["skipped"] == {}
    entry = manifest["cases"][2]
    assert entry == {
        "name": "walk-hide-jump", "source": "walk", "source_path": "walk", "kind": "hide-jump",
        "source_frames": 80, "frames": 70,
        "operations": [{"kind": "hide", "start": 32, "stop": 52}, {"kind": "cut", "start": 52, "stop": 62}],
        "hidden": [[32, 52]],
        "jump": {"from": 31, "to": 52, "distance_diagonals": round(31 / DIAG, 4)},
    }


def test_the_bench_is_deterministic_and_seeded_per_sequence(tmp_path: Path) -> None:
    source = tmp_path / "src"
    _fabricate(source, "walk")
    _fabricate(source, "stroll", speed=1.2)

    def tree(root: Path) -> dict[str, bytes]:
        files = sorted(p for p in root.rglob("*") if p.is_file())
        return {p.relative_to(root).as_posix(): p.read_bytes() for p in files}

    make_recovery_bench(source, tmp_path / "a", seed=5)
    make_recovery_bench(source, tmp_path / "b", seed=5)
    assert tree(tmp_path / "a") == tree(tmp_path / "b")
    # A sequence's draw depends on the seed and its name, not on the company it keeps.
    alone = make_recovery_bench(source, tmp_path / "c", ["walk"], seed=5)
    both = make_recovery_bench(source, tmp_path / "d", seed=5)
    assert [c.operations for c in alone] == [c.operations for c in both if c.source == "walk"]
    other = make_recovery_bench(source, tmp_path / "e", ["walk"], seed=6)
    assert [c.operations for c in other] != [c.operations for c in alone]
    assert json.loads((tmp_path / "e" / MANIFEST).read_text())["seed"] == 6


def test_regenerating_replaces_a_bench_and_refuses_other_folders(tmp_path: Path) -> None:
    source = tmp_path / "src"
    _fabricate(source, "walk")
    out = tmp_path / "bench"
    make_recovery_bench(source, out)
    make_recovery_bench(source, out, rules=BenchRules(kinds=("hide",)))
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "walk-hide"]
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="not a recovery bench"):
        make_recovery_bench(source, busy)
    with pytest.raises(InputError, match="no sequence named nope"):
        make_recovery_bench(source, tmp_path / "x", ["nope"])
    with pytest.raises(InputError, match="unknown bench kinds"):
        make_recovery_bench(source, tmp_path / "y", rules=BenchRules(kinds=("teleport",)))


def test_a_bench_is_never_emptied_or_left_half_made(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An earlier bench given as its own root was emptied (its cases removed, none made,
    exit 0); a run stopped part-way left case folders without a manifest, which the next
    run refused. The root may not lie in --out, and a bench is made beside --out and moved
    in whole: an earlier one stays as it was until the new one is complete."""
    import hclt_cli.eval.recovery_bench as bench

    source = tmp_path / "src"
    _fabricate(source, "walk")
    _fabricate(source, "run", speed=1.2)
    out = tmp_path / "bench"
    make_recovery_bench(source, out)
    before = sorted(p.name for p in out.iterdir())
    with pytest.raises(InputError, match="lies in --out"):
        make_recovery_bench(out, out)
    real_write = bench.write_case

    def fail_on_the_second(case, seq, *rules):  # type: ignore[no-untyped-def]
        if seq.name == "walk":
            raise KeyboardInterrupt
        real_write(case, seq, *rules)

    monkeypatch.setattr(bench, "write_case", fail_on_the_second)
    with pytest.raises(KeyboardInterrupt):
        make_recovery_bench(source, out, ["run", "walk"])
    monkeypatch.undo()
    assert sorted(p.name for p in out.iterdir()) == before  # the earlier bench, whole
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # nothing half made beside it
    cases = make_recovery_bench(source, tmp_path / "twice", ["walk", "walk"])  # one sequence, named twice
    assert len({c.name for c in cases}) == len(cases) and all(c.path.parent == tmp_path / "twice" for c in cases)
    with pytest.raises(InputError, match="no bench kinds"):
        make_recovery_bench(source, tmp_path / "none", rules=BenchRules(kinds=()))


def test_a_killed_runs_work_folder_goes_with_the_next_run(tmp_path: Path) -> None:
    """A run ended by SIGKILL cannot remove the folder it was making the bench in; the next
    run beside the same --out removes it, and leaves alone one whose run still exists."""
    source = tmp_path / "src"
    _fabricate(source, "walk")
    out = tmp_path / "bench"
    ended = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead, alive = (tmp_path / f".bench.making-{pid}" for pid in (int(ended.stdout), os.getppid()))
    for folder in (dead, alive):
        (folder / "walk_hide" / "img").mkdir(parents=True)
    make_recovery_bench(source, out)
    assert not dead.exists() and alive.is_dir()
    assert (out / MANIFEST).is_file()


@pytest.mark.parametrize(("signum", "status", "said"), [
    (signal.SIGTERM, 143, "hclt: error: terminated by SIGTERM; "),
    (signal.SIGINT, 130, "hclt: error: interrupted by Ctrl-C; "),
], ids=["SIGTERM", "SIGINT"])
def test_a_signal_part_way_leaves_out_as_it_was_and_nothing_beside_it(signum: int, status: int, said: str,
                                                                      data_root: Path, tmp_path: Path) -> None:
    """SIGTERM's default action ended the process before the work folder beside --out was
    removed, so every stopped run left a hidden copy of half a bench; Ctrl-C said only
    "Aborted!". The signal is sent once the run is writing its first case (the whole
    bench of the shared sequences takes far longer than the polling interval)."""
    out = tmp_path / "bench"
    proc = subprocess.Popen([sys.executable, "-m", "hclt_cli", "bench", "make-recovery", "--root", str(data_root),
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not any(p.is_dir() for p in tmp_path.glob(".bench.making-*/*")):
        time.sleep(0.01)
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == status, stderr
    lines = stderr.strip().splitlines()
    assert lines[-1] == f"{said}{out} is as it was before", stderr
    assert "Traceback" not in stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no --out, no work folder beside it


def test_hidden_region_is_grown_and_clipped() -> None:
    # 10x10 box at (20, 30): grown by 20 % + 4 px per side -> 22 x 22 around (25, 35).
    assert hidden_region(Box(20, 30, 10, 10), 100, 100) == (14, 24, 36, 46)
    assert hidden_region(Box(-5, 95, 10, 10), 100, 100) == (0, 89, 11, 100)


def test_paint_leaves_every_other_pixel_alone(tmp_path: Path) -> None:
    frame = read_frame(_fabricate(tmp_path, "walk", n=1) / "img" / "0001.jpg")
    box = Box(10, 20, SIZE, SIZE)
    painted = paint_over(frame, box)
    x1, y1, x2, y2 = hidden_region(box, frame.shape[1], frame.shape[0])
    outside = np.ones(frame.shape[:2], bool)
    outside[y1:y2, x1:x2] = False
    assert (painted[outside] == frame[outside]).all()
    # the checkerboard is gone: the fill is smooth (mean |Laplacian| 497 -> 9)
    assert _roughness(painted, box) < 0.1 * _roughness(frame, box)


def test_a_real_sequence_is_painted_only_where_the_target_was(data_root: Path, tmp_path: Path) -> None:
    rules = BenchRules(kinds=("hide",))
    (case,) = make_recovery_bench(data_root, tmp_path / "bench", ["Crossing"], rules=rules)
    src = next(s for s in discover(data_root) if s.name == "Crossing")
    assert case.operations == (Operation("hide", 48, 78),)  # 120 frames: 30 from 48
    out = load_sequence(case.path)
    fast = cv2.FastFeatureDetector.create()
    for k in (48, 63, 77):
        before, after = read_frame(src.frames[k]), read_frame(out.frames[k])
        box = src.gt[k]
        assert box is not None and out.gt[k] is None
        x1, y1, x2, y2 = hidden_region(box, before.shape[1], before.shape[0], rules)
        outside = np.ones(before.shape[:2], bool)
        outside[y1:y2, x1:x2] = False
        assert (after[outside] == before[outside]).all()
        diff = np.abs(after[y1:y2, x1:x2].astype(int) - before[y1:y2, x1:x2].astype(int))
        assert diff.mean() > 10, f"frame {k}: the region hardly changed ({diff.mean():.1f})"
        inner = (slice(y1 + 3, y2 - 3), slice(x1 + 3, x2 - 3))  # FAST needs a 3 px ring
        corners_before = len(fast.detect(cv2.cvtColor(before[inner], cv2.COLOR_BGR2GRAY)))
        corners_after = len(fast.detect(cv2.cvtColor(after[inner], cv2.COLOR_BGR2GRAY)))
        # the target's corners go with it (33 -> 1, 42 -> 7, 54 -> 2 FAST corners)
        assert corners_after <= corners_before // 5, (k, corners_before, corners_after)
    assert out.frames[47].read_bytes() == src.frames[47].read_bytes()
    assert out.frames[78].read_bytes() == src.frames[78].read_bytes()


def test_a_refused_bench_is_one_line_on_stderr(tmp_path: Path) -> None:
    """Off a terminal, the transient progress bar left a blank line before the error's."""
    import hclt_process

    result = hclt_process.hclt_here("bench", "make-recovery", "--root", str(tmp_path / "nowhere"),
                                    "--out", str(tmp_path / "bench"))
    assert result.returncode == 2
    assert result.stderr == f"hclt: error: dataset root {tmp_path / 'nowhere'} is not a directory\n", result.stderr
