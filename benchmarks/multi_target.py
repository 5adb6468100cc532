"""Two targets at once on one RD budget, against each target tracked alone.

Two sequences of ``HCLT_DATA_ROOT`` are put side by side into one clip (a PNG folder, so
no pixel changes: the second sequence is shifted right by the first one's width, and the
shorter of two heights is padded with black at the bottom), cut to the shorter sequence's
length. Then, on the same decoded frames, in alternation so that machine load hits every
run alike:

- **single**: ``hclt:lightfc`` (the ``pc`` profile) on each sequence's own frames, at the
  defaults — the reference each target is held to;
- **single at the setting**: the same with the setting's parameters (what the setting
  does to one target alone);
- **multi**: both targets at once in the side-by-side clip (:mod:`hclt_cli.loop.multi`:
  one hybrid per target, one set of RD sessions, one RD budget whose rate is the RD calls
  per frame across both targets).

Reported per setting (the defaults, and ``switching.rd_budget=0.25`` unless ``--settings``
says otherwise): each target's success AUC against its single-target AUC on its own
sequence (the bar: at least single − 0.02), and the tracker FPS of the multi run (frames
/ time inside the loop's step, init excluded) against the single-target FPS: the
harmonic mean of the two single runs' FPS, ``2n / (T_A + T_B)`` — the rate one target
alone is tracked at on these frames — so that two independent trackers run one after
the other would score 0.5 (the bar: at least 0.6). Both use the modelled scheduling
clock (as ``hclt track`` does for a file) and run the distracted search inline (as
``hclt eval`` does; on its worker thread a search's calls land in whichever frame it
finishes in): the boxes, and so the AUCs, are the same on an idle and a busy machine;
only the FPS figures depend on the load. FPS are medians over
``--repeats`` runs. Beside them, the same ratio on the modelled clock (the ``pc``
profile's cost of every detector call and of the loop's own step): single runs cost the
sum of their steps, a multi frame whose targets stepped at once its dearest target's
step, one whose targets stepped in turn the sum. It is the ratio two free cores would
give with every RD call on one thread, no GIL and no memory traffic between them: the
same on any machine, it shows what a change of the loop does to the overlap (a lone
call on both cores, as the group now runs it, can take the measured ratio above it).

The single runs are ``hclt track``'s: the RD on one onnxruntime thread, as the ``pc``
profile runs it (the other core decodes, logs and searches). The multi run is too, so
its targets step at once on two threads and each RD call may use both cores (the
group's runtime, :meth:`~hclt_cli.trackers.TrackerBuilder.group_runtime`). Beside the
bar's ratio, the multi FPS is also set against one target whose RD has every core's
threads: what one target alone would get from the same cores.

    python benchmarks/multi_target.py [--pairs Biker,MotorRolling bag,Surfer]
        [--scenes Jogging2:108,96,32,100] [--settings defaults switching.rd_budget=0.25]
        [--repeats 3] [--frames N] [--clip-dir DIR] [--json out.json]

``--scenes`` tracks, in one sequence's own frames, its ground-truth target and a second
one given by its first-frame box (no ground truth: only the first target is scored), and
counts the frames on which the two tracks lie on one object — two targets in one scene,
where one passes or hides the other.

The equivalent command for one clip: ``hclt track CLIP_DIR --init A --init B`` (the
boxes are printed). OpenCV on 1 thread.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from hclt_cli.eval.datasets import Sequence, load_sequence, read_frame
from hclt_cli.eval.metrics import sequence_metrics
from hclt_cli.geometry import Box, parse_box
from hclt_cli.loop.rivals import OVERLAP, overlap
from hclt_cli.params import load_profile
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.trackers import TrackerBuilder

AUC_MARGIN = 0.02
FPS_BAR = 0.6


def side_by_side(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a`` and ``b`` in one frame, ``b`` to the right; the lower one padded below."""
    height = max(a.shape[0], b.shape[0])
    out = np.zeros((height, a.shape[1] + b.shape[1], 3), np.uint8)
    out[: a.shape[0], : a.shape[1]] = a
    out[: b.shape[0], a.shape[1]:] = b
    return out


def shifted(box: Box | None, dx: float) -> Box | None:
    return None if box is None else Box(box.x + dx, box.y, box.w, box.h)


def run_single(builder: TrackerBuilder, params: Any, frames: list[np.ndarray],
               start: Box, threads: int = 1) -> tuple[list[Box], float, float]:
    """Boxes of every frame (the init frame's first), seconds inside the steps, and the
    steps' modelled seconds (the profile's costs); the RD on ``threads`` onnxruntime threads."""
    tracker = builder.hybrid(params, RuntimeConfig(intra_op_threads=threads))
    try:
        tracker.init(frames[0], start)
        boxes, spent, modelled = [start], 0.0, 0.0
        for frame in frames[1:]:
            t0 = time.perf_counter()
            record = tracker.step(frame)
            spent += time.perf_counter() - t0
            boxes.append(record.box)
            modelled += tracker.clock.step_seconds(record.rd_calls, record.fd_calls, 0.0)
        return boxes, spent, modelled
    finally:
        tracker.close()


def run_multi(builder: TrackerBuilder, params: Any, frames: list[np.ndarray],
              starts: list[Box]) -> tuple[list[list[Box]], float, float, float]:
    """Each target's boxes, seconds inside the steps, RD calls per frame (all targets),
    and the steps' modelled seconds: a frame whose targets stepped at once costs its
    dearest target's step, one whose targets stepped in turn the sum."""
    group = builder.multi(params, RuntimeConfig(intra_op_threads=1), len(starts))
    try:
        group.init(frames[0], starts)
        boxes: list[list[Box]] = [[s] for s in starts]
        spent, rd_calls, modelled = 0.0, 0, 0.0
        for frame in frames[1:]:
            together = group.frames_together
            t0 = time.perf_counter()
            result = group.step(frame)
            spent += time.perf_counter() - t0
            for target, record in zip(boxes, result.records, strict=True):
                target.append(record.box)
            rd_calls += sum(r.rd_calls for r in result.records)
            costs = [group.clock.step_seconds(r.rd_calls, r.fd_calls, 0.0) for r in result.records]
            modelled += max(costs) if group.frames_together > together else sum(costs)
        return boxes, spent, rd_calls / (len(frames) - 1), modelled
    finally:
        group.close()


def auc(name: str, boxes: list[Box], truth: list[Box | None]) -> float:
    return sequence_metrics(name, boxes, truth).auc


def parse_setting(text: str) -> dict[str, str]:
    if text == "defaults":
        return {}
    return dict(item.split("=", 1) for item in text.split(","))


def shared_sequence(root: Path, name: str) -> Sequence:
    """The shared sequence ``name``, in the OTB or the VOT layout."""
    folder = root / "otb" / name
    return load_sequence(folder) if folder.is_dir() else load_sequence(root / "vot" / name, "vot")


def bench_pair(names: tuple[str, str], settings: list[str], repeats: int, frames_cap: int | None,
               clip_root: Path) -> dict[str, Any]:
    root = Path(os.environ["HCLT_DATA_ROOT"])
    seqs = [shared_sequence(root, n) for n in names]
    n = min(len(s.frames) for s in seqs)
    if frames_cap:
        n = min(n, frames_cap)
    own = [[read_frame(p) for p in s.frames[:n]] for s in seqs]
    truth = [list(s.gt[:n]) for s in seqs]
    dx = own[0][0].shape[1]
    clip = [side_by_side(a, b) for a, b in zip(own[0], own[1], strict=True)]
    folder = clip_root / f"{names[0]}+{names[1]}"
    folder.mkdir(parents=True, exist_ok=True)
    for i, frame in enumerate(clip):
        cv2.imwrite(str(folder / f"{i + 1:05d}.png"), frame)
    starts = [seqs[0].init_box, shifted(seqs[1].init_box, dx)]
    assert starts[1] is not None
    clip_truth = [truth[0], [shifted(b, dx) for b in truth[1]]]
    print(f"\n{names[0]} + {names[1]}: {n} frames, clip {clip[0].shape[1]}x{clip[0].shape[0]} in {folder}")
    print("  hclt track " + str(folder) + "".join(f" --init {','.join(f'{v:g}' for v in b.as_tuple())}"
                                                 for b in starts))

    builder = TrackerBuilder()
    base = load_profile("pc").params({"switching.clock": "modelled", "recovery.worker": "inline"})
    single_auc: list[float] = []
    single_s: list[list[float]] = [[], []]
    every_core_s: list[list[float]] = [[], []]
    single_modelled = [0.0, 0.0]
    result: dict[str, Any] = {"pair": list(names), "frames": n, "settings": {}}
    runs: dict[str, dict[str, Any]] = {}
    for repeat in range(repeats):
        for i in range(2):
            boxes, spent, modelled = run_single(builder, base, own[i], seqs[i].init_box)
            single_s[i].append(spent)
            every_core_s[i].append(run_single(builder, base, own[i], seqs[i].init_box, os.cpu_count() or 1)[1])
            if repeat == 0:
                single_auc.append(auc(names[i], boxes, truth[i]))
                single_modelled[i] = modelled
        for setting in settings:
            params = base.with_values(parse_setting(setting))
            run = runs.setdefault(setting, {"multi_s": []})
            boxes_m, spent_m, rd_per_frame, modelled_m = run_multi(builder, params, clip, [s for s in starts if s])
            run["multi_s"].append(spent_m)
            if repeat == 0:
                run["auc"] = [auc(names[i], boxes_m[i], clip_truth[i]) for i in range(2)]
                run["rd_calls_per_frame"] = rd_per_frame
                run["modelled_ratio"] = sum(single_modelled) / (2 * modelled_m)
            if setting != "defaults" and repeat == 0:  # printed beside: the ratios are against the defaults
                for i in range(2):
                    boxes, _, _ = run_single(builder, params, own[i], seqs[i].init_box)
                    run.setdefault("single_auc_at_setting", []).append(auc(names[i], boxes, truth[i]))
    tracked = n - 1
    single_fps = [tracked / statistics.median(s) for s in single_s]
    harmonic = 2 * tracked / (statistics.median(single_s[0]) + statistics.median(single_s[1]))
    every_core = 2 * tracked / (statistics.median(every_core_s[0]) + statistics.median(every_core_s[1]))
    print(f"  single hclt:lightfc (defaults): AUC {single_auc[0]:.3f} / {single_auc[1]:.3f}, "
          f"FPS {single_fps[0]:.1f} / {single_fps[1]:.1f} (harmonic {harmonic:.1f}; "
          f"{every_core:.1f} with the RD on {os.cpu_count()} threads)")
    for setting, run in runs.items():
        fps = tracked / statistics.median(run["multi_s"])
        ratio = fps / harmonic
        margins = [run["auc"][i] - single_auc[i] for i in range(2)]
        ok_auc = all(m >= -AUC_MARGIN for m in margins)
        line = (f"  multi [{setting}]: AUC {run['auc'][0]:.3f} ({margins[0]:+.3f}) / {run['auc'][1]:.3f} "
                f"({margins[1]:+.3f}) {'meets' if ok_auc else 'MISSES'} single−{AUC_MARGIN}; FPS {fps:.1f} = "
                f"{ratio:.2f}× single {'meets' if ratio >= FPS_BAR else 'MISSES'} {FPS_BAR}× "
                f"({fps / every_core:.2f}× single with the RD on every core); "
                f"modelled on two cores {run['modelled_ratio']:.2f}×; "
                f"RD calls/frame (both) {run['rd_calls_per_frame']:.2f}")
        if "single_auc_at_setting" in run:
            alone = run["single_auc_at_setting"]
            line += f"; single at the setting: AUC {alone[0]:.3f} / {alone[1]:.3f}"
        print(line)
        result["settings"][setting] = {"multi_auc": run["auc"], "auc_margin": margins, "multi_fps": fps,
                                       "fps_ratio": ratio, "fps_ratio_every_core": fps / every_core,
                                       "modelled_ratio": run["modelled_ratio"],
                                       "rd_calls_per_frame": run["rd_calls_per_frame"],
                                       "single_auc_at_setting": run.get("single_auc_at_setting")}
    result.update({"single_auc": single_auc, "single_fps": single_fps, "single_fps_harmonic": harmonic,
                   "single_fps_harmonic_every_core": every_core})
    return result


def bench_scene(name: str, other: Box, settings: list[str], repeats: int, frames_cap: int | None) -> dict[str, Any]:
    """One sequence's ground-truth target and ``other``, a second target in the same
    frames: the first target's AUC against it alone, the frames on which the two tracks
    lie on one object (their boxes' overlap at least half the smaller one), and the FPS
    ratio against the first target alone."""
    seq = shared_sequence(Path(os.environ["HCLT_DATA_ROOT"]), name)
    n = min(len(seq.frames), frames_cap or len(seq.frames))
    frames = [read_frame(p) for p in seq.frames[:n]]
    truth = list(seq.gt[:n])
    start = seq.init_box
    assert start is not None
    first, second = (",".join(f"{v:g}" for v in b.as_tuple()) for b in (start, other))
    print(f"\n{name} ({n} frames), a second target at {second}")
    print(f"  hclt track {seq.frames[0].parent} --init {first} --init {second}")
    builder = TrackerBuilder()
    base = load_profile("pc").params({"switching.clock": "modelled", "recovery.worker": "inline"})
    result: dict[str, Any] = {"scene": name, "other": list(other.as_tuple()), "frames": n, "settings": {}}
    for setting in settings:
        params = base.with_values(parse_setting(setting))
        single_s, multi_s = [], []
        for _ in range(repeats):
            boxes, spent, _ = run_single(builder, params, frames, start)
            single_s.append(spent)
            both, spent_m, rd_per_frame, _ = run_multi(builder, params, frames, [start, other])
            multi_s.append(spent_m)
        alone, together = auc(name, boxes, truth), auc(name, both[0], truth)
        on_one = sum(overlap(a, b) >= OVERLAP for a, b in zip(both[0], both[1], strict=True))
        ratio = statistics.median(single_s) / statistics.median(multi_s)
        print(f"  [{setting}]: AUC alone {alone:.3f}, with the second target {together:.3f} ({together - alone:+.3f}); "
              f"frames with both tracks on one object {on_one}; FPS {ratio:.2f}× one target alone; "
              f"RD calls/frame (both) {rd_per_frame:.2f}")
        result["settings"][setting] = {"auc_alone": alone, "auc_multi": together, "frames_on_one_object": on_one,
                                       "fps_ratio": ratio, "rd_calls_per_frame": rd_per_frame}
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", nargs="*", default=["Biker,MotorRolling"])
    parser.add_argument("--scenes", nargs="*", default=[], metavar="SEQUENCE:X,Y,W,H",
                        help="a sequence's own target and a second one in its first frame")
    parser.add_argument("--settings", nargs="+", default=["defaults", "switching.rd_budget=0.25"])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--frames", type=int, default=None, help="cut every clip to this many frames")
    parser.add_argument("--clip-dir", type=Path, default=None, help="keep the clips here (default: a temp folder)")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        clip_root = args.clip_dir or Path(tmp)
        results = [bench_pair(tuple(p.split(",")), args.settings, args.repeats, args.frames, clip_root)
                   for p in args.pairs]
    for scene in args.scenes:
        name, _, box = scene.partition(":")
        results.append(bench_scene(name, parse_box(box), args.settings, args.repeats, args.frames))
    if args.json:
        args.json.write_text(json.dumps(results, indent=2, allow_nan=False))


if __name__ == "__main__":
    main()
