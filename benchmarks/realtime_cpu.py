"""What a tracker following a camera costs the machine: process CPU time per frame of
``hclt track --realtime`` at the ``pc`` defaults against the same run with ``--rd-only``.

A robot tracks at the camera's rate, not as fast as it can, and what the tracker leaves
of the CPU is what its other work gets. Each sequence below the data root becomes a
30 FPS MPEG-4 Part 2 clip of its frames; ``hclt track CLIP --realtime`` replays it at that
rate through the live sampler with every output on, once as the hybrid and once with
``--rd-only`` (the RD on every frame, the loop otherwise the same), alternating in each of
``--repeats`` rounds. From each run's ``report.json``: ``cpu_ms_per_frame`` (every thread:
decoding, sampler, tracking, outputs), the RD share, and whether the tracker kept up with
the stream once it was tracking (``sampler.kept_up``; frames lost while the models load
are ``lost_at_start``). The total is the CPU time of all runs over all their frames.

    python benchmarks/realtime_cpu.py [--sequences Girl,Jogging2] [--rd lightfc] [--frames 900] [--repeats 1]
        [--json out.json]

Models come from ``HCLT_MODEL_DIR``, the sequences from ``HCLT_DATA_ROOT`` (or
``--data-root``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from clips import FPS, write_ping_pong
from rich.console import Console
from rich.progress import track
from rich.table import Table

from hclt_cli.eval.datasets import discover, read_frame, select_sequences
from hclt_cli.io.json_out import write_json

MODES = {"hybrid": (), "rd-only": ("--rd-only",)}


def run(clip: Path, box: str, extra: tuple[str, ...], out: Path) -> dict[str, Any]:
    done = subprocess.run([sys.executable, "-m", "hclt_cli", "track", str(clip), "--init", box, "--realtime",
                           "--out", str(out), *extra], capture_output=True, text=True)
    if done.returncode != 0:
        lines = done.stderr.strip().splitlines()
        raise SystemExit(f"hclt track {clip.name} {' '.join(extra)} failed ({done.returncode}): "
                         f"{lines[-1] if lines else ''}")
    report = json.loads((out / "report.json").read_text())
    sampler = report["sampler"]
    return {"frames": report["frames"], "cpu_ms": report["cpu_ms_per_frame"], "rd_share": report["rd_share"],
            "kept_up": sampler["kept_up"], "lost_at_start": sampler["lost_at_start"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-root", type=Path, default=Path(os.environ.get("HCLT_DATA_ROOT", "../shared/data")))
    parser.add_argument("--sequences", help="comma-separated names (default: every sequence)")
    parser.add_argument("--rd", help="the RD (default: the pc profile's)")
    parser.add_argument("--frames", type=int, default=900, help="shortest clip, frames (900 = 30 s)")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--json", type=Path, help="also write the measurements here")
    args = parser.parse_args()
    sequences = select_sequences(discover(args.data_root), args.sequences)
    rd = ("--rd", args.rd) if args.rd else ()
    runs: dict[str, dict[str, list[dict[str, Any]]]] = {s.name: {m: [] for m in MODES} for s in sequences}
    with tempfile.TemporaryDirectory(prefix="hclt-realtime-") as tmp:
        jobs = [(r, s) for r in range(args.repeats) for s in sequences]
        for r, seq in track(jobs, description="clips replayed at 30 FPS"):
            clip = Path(tmp) / f"{seq.name}.mp4"
            if not clip.exists():
                write_ping_pong([read_frame(p) for p in seq.frames], max(args.frames, len(seq.frames)), clip)
            box = ",".join(f"{v:.2f}" for v in seq.init_box.as_tuple())
            order = list(MODES) if r % 2 == 0 else list(reversed(MODES))
            for mode in order:
                out = Path(tmp) / f"{seq.name}-{mode}-{r}"
                runs[seq.name][mode].append(run(clip, box, (*MODES[mode], *rd), out))

    table = Table(title=f"hclt track --realtime at {FPS:.0f} FPS, every output on: process CPU ms per frame "
                        f"(median of {args.repeats})")
    for column in ("sequence", "frames", "hybrid", "rd-only", "ratio", "RD share", "kept up (hybrid / rd-only)"):
        table.add_column(column, justify="left" if column == "sequence" else "right")
    totals = {m: [0.0, 0] for m in MODES}
    for name, by_mode in runs.items():
        cpu = {m: statistics.median(x["cpu_ms"] for x in by_mode[m]) for m in MODES}
        for m in MODES:
            totals[m][0] += sum(x["cpu_ms"] * x["frames"] for x in by_mode[m])
            totals[m][1] += sum(x["frames"] for x in by_mode[m])
        kept = " / ".join("yes" if all(x["kept_up"] for x in by_mode[m]) else "no" for m in MODES)
        table.add_row(name, str(by_mode["hybrid"][0]["frames"]), f"{cpu['hybrid']:.2f}", f"{cpu['rd-only']:.2f}",
                      f"{cpu['hybrid'] / cpu['rd-only']:.2f}×",
                      f"{statistics.median(x['rd_share'] for x in by_mode['hybrid']):.0%}", kept)
    mean = {m: totals[m][0] / totals[m][1] for m in MODES}
    table.add_row("all", str(totals["hybrid"][1]), f"{mean['hybrid']:.2f}", f"{mean['rd-only']:.2f}",
                  f"{mean['hybrid'] / mean['rd-only']:.2f}×", "", "", style="bold")
    Console().print(table)
    if args.json:
        write_json(args.json, {"fps": FPS, "rd": args.rd, "runs": runs,
                               "cpu_ms_per_frame": mean, "ratio": mean["hybrid"] / mean["rd-only"]})


if __name__ == "__main__":
    main()
