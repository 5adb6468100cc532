"""Memory over a long run: does ``hclt track`` hold its resident size, or grow per frame?

A tracker left running on a 4 GB board for a day must not grow with the frames it has
seen. This script makes a long video by looping the project's sample clip (MJPG AVI,
``--frames`` frames), runs ``hclt track`` on it with every output on (the target jumps
back at each loop, so the LOST and recovery paths run too), and samples the process's
resident set size (``VmRSS``) as the CSV grows. It prints the RSS once the run has warmed
up (``--warmup`` frames: models loaded, buffers at size) and at the end, and the growth
per frame between them.

    python benchmarks/memory_soak.py [--frames 20000] [--rd vittrack] [--warmup 1000] [--no-video] [--no-mcap]

Models come from ``HCLT_MODEL_DIR`` (LightFC fp32 from the user cache).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

SAMPLE = Path(__file__).resolve().parents[1] / "samples" / "synthetic"


def looped_video(path: Path, frames: int) -> None:
    clip = cv2.VideoCapture(str(SAMPLE / "clip.mp4"))
    images = []
    while True:
        ok, image = clip.read()
        if not ok:
            break
        images.append(image)
    h, w = images[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 30.0, (w, h))
    for i in range(frames):
        writer.write(images[i % len(images)])
    writer.release()


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def rows(csv_path: Path) -> int:
    try:
        with csv_path.open("rb") as f:
            return max(sum(1 for _ in f) - 1, 0)
    except OSError:
        return 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20000)
    parser.add_argument("--warmup", type=int, default=1000)
    parser.add_argument("--rd", default="vittrack")
    parser.add_argument("--no-video", action="store_true", help="passed to hclt track, to find what grows")
    parser.add_argument("--no-mcap", action="store_true", help="passed to hclt track, to find what grows")
    args = parser.parse_args()
    console = Console()
    with tempfile.TemporaryDirectory(prefix="hclt-soak-") as tmp:
        video, out = Path(tmp) / "long.avi", Path(tmp) / "run"
        looped_video(video, args.frames)
        box = (SAMPLE / "groundtruth_rect.txt").read_text().splitlines()[0]
        proc = subprocess.Popen([sys.executable, "-m", "hclt_cli", "track", str(video), "--init", box,
                                 "--rd", args.rd, "--out", str(out),
                                 *(["--no-video"] if args.no_video else []), *(["--no-mcap"] if args.no_mcap else [])],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        samples: list[tuple[int, float]] = []
        columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
        with Progress(*columns, console=console) as progress:
            task = progress.add_task(f"hclt track, RD {args.rd}", total=args.frames)
            while proc.poll() is None:
                done, rss = rows(out / "track.csv"), rss_mb(proc.pid)
                if rss is not None:
                    samples.append((done, rss))
                progress.update(task, completed=done)
                time.sleep(0.5)
        if proc.returncode != 0:
            raise SystemExit(f"hclt track exited {proc.returncode}")
        warm = [s for s in samples if s[0] >= args.warmup]
        if len(warm) < 2:
            raise SystemExit("the run ended before the warm-up: use more --frames or a smaller --warmup")
        (f0, r0), (f1, r1) = warm[0], warm[-1]
        console.print(f"RSS after {f0} frames: {r0:.1f} MB; after {f1} frames: {r1:.1f} MB; "
                      f"growth {r1 - r0:+.1f} MB ({(r1 - r0) * 1024 / max(f1 - f0, 1):+.3f} KB per frame); "
                      f"peak {max(r for _, r in samples):.1f} MB")


if __name__ == "__main__":
    main()
