"""Where ``hclt track``'s time goes: decoding, tracking, and each output, on and off.

A video is made from one sequence (default ``otb/uav123_wakeboard7``, played forwards
and backwards until ``--frames`` frames, so the motion stays continuous) at each
``--heights`` height and stored as an MPEG-4 Part 2 ``.mp4``. On it, in one run:

* **decode only**: ``cv2.VideoCapture.read`` in a loop, the ceiling of any pipeline;
* ``hclt track`` with only the CSV (``--no-video --no-mcap``), the reference row;
* with the annotated video, with the MCAP log (its images as the H.264 stream, the
  default, or as JPEG with ``--mcap-images jpeg``), with all outputs (the H.264 MP4 and
  the MCAP log sharing one encode; the JPEG log; an MPEG-4 Part 2 MP4, which leaves the
  log an H.264 encode of its own), each with sinks and decoding on their own threads;
* all outputs with ``--inline-io``: decoding and every sink on the tracking thread, one
  after the other.

With ``--live``, the clip is also served as an MJPEG stream over loopback HTTP at 30 FPS
(the test suite's stand-in camera) and tracked live, with no outputs and with all of
them: a live run never waits for a sink, so the rows show what each sink had to drop
(``images dropped``) and what the sampler dropped because tracking fell behind the camera
(``rate drops``).

Runs of the same row are interleaved across ``--repeats`` rounds (a busy moment of the
host then hits every row alike) and the median is shown. Each row gives pipeline and
tracker FPS from the run's ``report.json``, its pipeline FPS as a share of the reference
row, its CPU time per frame (all threads), and the CPU-bound ceiling that puts on this
machine's cores, ``cores × 1000 / CPU ms per frame`` (no threading makes the work of a
frame take less CPU than it does), as FPS, as a share of the reference row and as what
the run reached of it; then the MP4's and the MCAP log's bytes per frame and their ratio.

    python benchmarks/pipeline_throughput.py [--rd vittrack] [--frames 536] [--heights 360,720] [--repeats 3] [--live]
        [--trace]

``--trace`` runs ``hclt track`` with ``HCLT_TRACE=1`` (:mod:`hclt_cli.io.stage_trace`) and
adds a table per height and row: each pipeline thread's wall time per frame waiting for
input, working and waiting to hand on, its CPU and run-queue time, the time it slept while
working (the GIL, a lock), and the CPU of the process's other threads (onnxruntime's,
x264's, OpenCV's pools), all in milliseconds per frame, median over the repeats.

``--before DIR`` also runs every row with ``PYTHONPATH=DIR`` (another checkout of hclt, such
as ``main``), interleaved with this tree's runs, as rows marked ``(before)``; each row of
this tree then shows its pipeline FPS as a share of its ``(before)`` row (``× before``).

``--rd lightfc`` is the ``pc`` profile's own RD, so those rows are the defaults. Models
come from ``HCLT_MODEL_DIR``, the sequence from ``HCLT_DATA_ROOT`` (or ``--data-root``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
from clips import write_ping_pong
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from hclt_cli.eval.datasets import load_sequence, read_frame


@dataclass(frozen=True)
class Row:
    label: str
    args: tuple[str, ...]
    stalled_viewer: bool = False
    """Connect a Foxglove viewer to the run's ``--live`` server that subscribes and then
    never reads."""


REFERENCE = "tracker + CSV"
ROWS = (
    Row(REFERENCE, ("--no-video", "--no-mcap")),
    Row("+ video (H.264)", ("--no-mcap", "--video-codec", "h264")),
    Row("+ video (MPEG-4 Part 2)", ("--no-mcap", "--video-codec", "mp4v")),
    Row("+ MCAP (H.264 stream)", ("--no-video",)),
    Row("+ MCAP (JPEG)", ("--no-video", "--mcap-images", "jpeg")),
    Row("all outputs (H.264, one encode)", ("--video-codec", "h264")),
    Row("all outputs (H.264 video, JPEG MCAP)", ("--video-codec", "h264", "--mcap-images", "jpeg")),
    Row("all outputs (MPEG-4 Part 2 video, H.264 MCAP)", ("--video-codec", "mp4v")),
    Row("all outputs (H.264, one encode), --inline-io", ("--video-codec", "h264", "--inline-io")),
    Row("tracker + CSV, --live, nobody watching", ("--no-video", "--no-mcap", "--live", "127.0.0.1:0")),
    Row("tracker + CSV, --live, a viewer that stopped reading", ("--no-video", "--no-mcap", "--live", "127.0.0.1:0"),
        stalled_viewer=True),
)


def make_clip(sequence: Path, frames: int, height: int, path: Path) -> str:
    """Write the clip; return the first frame's box, scaled, as ``X,Y,W,H``."""
    seq = load_sequence(sequence)
    images = [read_frame(p) for p in seq.frames]
    scale = height / images[0].shape[0]
    size = (round(images[0].shape[1] * scale / 2) * 2, height)
    write_ping_pong([cv2.resize(image, size, interpolation=cv2.INTER_AREA) for image in images], frames, path)
    box = seq.init_box
    return ",".join(f"{v * scale:.1f}" for v in (box.x, box.y, box.w, box.h))


def decode_fps(path: Path) -> float:
    capture = cv2.VideoCapture(str(path))
    t0, n = time.perf_counter(), 0
    while capture.read()[0]:
        n += 1
    return n / (time.perf_counter() - t0)


LIVE_ROWS = (Row("live: tracker + CSV", ("--no-video", "--no-mcap")), Row("live: all outputs", ()))
LIVE_FPS = 30.0


TESTS = Path(__file__).resolve().parents[1] / "tests"
"""The test suite's stand-ins: the MJPEG camera and the Foxglove viewer."""


def serve_and_track(clip: Path, box: str, rd: str, row: Row, out: Path) -> dict[str, Any]:
    """Track the clip served as a live MJPEG stream at :data:`LIVE_FPS`."""
    sys.path.insert(0, str(TESTS))
    from mjpeg_server import MjpegServer, jpegs_of

    capture, images = cv2.VideoCapture(str(clip)), []
    while (image := capture.read()[1]) is not None:
        images.append(image)
    server = MjpegServer(jpegs_of(images), fps=LIVE_FPS)
    try:
        return track(server.url, box, rd, Row(row.label, (*row.args, "--param", "reconnect_attempts=0")), out,
                     ok=(0, 3))
    finally:
        server.close()


TRACE = False
"""``--trace``: run with ``HCLT_TRACE=1`` and keep each run's per-thread accounting."""


BEFORE = " (before)"


def track(clip: Path | str, box: str, rd: str, row: Row, out: Path, ok: tuple[int, ...] = (0,),
          pythonpath: str | None = None) -> dict[str, Any]:
    env = {**os.environ, "COLUMNS": "200", **({"HCLT_TRACE": "1"} if TRACE else {}),
           **({"PYTHONPATH": pythonpath} if pythonpath else {})}
    for name in ("HCLT_MODEL_DIR", "HCLT_CACHE_DIR"):  # the run's cwd is the other checkout's with --before
        if env.get(name):
            env[name] = str(Path(env[name]).resolve())
    proc = subprocess.Popen([sys.executable, "-m", "hclt_cli", "track", str(clip), "--init", box, "--rd", rd,
                             "--out", str(out), *row.args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, env=env, cwd=pythonpath)  # -m puts the cwd first on sys.path
    assert proc.stderr is not None
    viewer, lines = None, []
    for line in proc.stderr:
        lines.append(line)
        if row.stalled_viewer and line.startswith("live view: "):
            sys.path.insert(0, str(TESTS))
            from foxglove_viewer import Viewer

            viewer = Viewer(line.split()[2], ("/camera/image", "/hclt/state"))  # and never reads
            break
    lines.extend(proc.stderr)
    proc.wait()
    if viewer is not None:
        viewer.close()
    if proc.returncode not in ok:
        raise SystemExit(f"hclt track {' '.join(row.args)} failed ({proc.returncode}): "
                         f"{lines[-1].strip() if lines else ''}")
    report = json.loads((out / "report.json").read_text())
    dropped = sum(s["images_dropped"] for s in report.get("sinks", {}).values())
    sampler = report.get("sampler", {})
    frames = report["frames"]
    sizes = {name: (out / f"track.{name}").stat().st_size / frames if (out / f"track.{name}").exists() else 0.0
             for name in ("mp4", "mcap")}
    return {"pipeline": report["fps"]["pipeline"], "tracker": report["fps"]["tracker"],
            "cpu_ms": report["cpu_ms_per_frame"], "dropped": dropped, "frames": frames,
            "received": sampler.get("received", 0), "rate_drops": sampler.get("dropped_rate", 0),
            "mp4_bytes": sizes["mp4"], "mcap_bytes": sizes["mcap"],
            **({"trace": trace_ms(report["trace"], frames)} if "trace" in report else {})}


TRACE_COLUMNS = ("in", "work", "out", "work: CPU", "work: run queue", "work: slept", "thread CPU",
                 "loop blocked on it")
"""Wall time waiting for input, working and waiting to hand on; the work's wall time split
into CPU, run queue (no free core) and sleep (the GIL, a lock); the thread's CPU in every
state; the time the loop waited for this sink's frame slots."""


def trace_ms(trace: dict[str, Any], frames: int) -> dict[str, dict[str, float]]:
    """A run's trace (:func:`hclt_cli.io.stage_trace.report`) as milliseconds per frame,
    by stage and :data:`TRACE_COLUMNS`, and the process's other threads' CPU."""
    per = 1000.0 / max(1, frames)
    stages: dict[str, dict[str, float]] = {}
    for name, stage in trace["stages"].items():
        seconds, caller = stage["seconds"], stage.get("caller", {})
        work = seconds["work"]
        stages[name] = {"in": seconds["in"]["wall"] * per, "work": work["wall"] * per,
                        "out": seconds["out"]["wall"] * per, "work: CPU": work["cpu"] * per,
                        "work: run queue": work["runqueue"] * per,
                        "work: slept": (work["wall"] - work["cpu"] - work["runqueue"]) * per,
                        "thread CPU": sum(v["cpu"] for v in seconds.values()) * per,
                        "loop blocked on it": sum(c["seconds"] for c in caller.values()) * per}
    others = trace["other_threads"]
    stages[f"other threads ({others['threads']})"] = {"thread CPU": others["cpu_s"] * per,
                                                      "work: run queue": others["runqueue_s"] * per}
    stages["process"] = {"thread CPU": trace["process_cpu_s"] * per}
    return stages


def trace_table(title: str, rs: list[dict[str, Any]]) -> Table:
    """The median over ``rs`` of each stage's :data:`TRACE_COLUMNS`."""
    table = Table(title=title)
    for name in ("thread", *TRACE_COLUMNS):
        table.add_column(name + ("" if name == "thread" else " ms/f"), justify="left" if name == "thread" else "right")
    for stage in rs[0]["trace"]:
        values = [r["trace"].get(stage, {}) for r in rs]
        table.add_row(stage, *(f"{statistics.median(v.get(c, 0.0) for v in values):.2f}"
                               if c in values[0] else "" for c in TRACE_COLUMNS))
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-root", type=Path, default=Path(os.environ.get("HCLT_DATA_ROOT", "../shared/data")))
    parser.add_argument("--sequence", default="otb/uav123_wakeboard7")
    parser.add_argument("--rd", default="vittrack")
    parser.add_argument("--frames", type=int, default=536)
    parser.add_argument("--heights", default="360,720")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--live", action="store_true", help="add the live MJPEG rows")
    parser.add_argument("--only", default=None, metavar="TEXT[,TEXT...]",
                        help="run only the rows whose label contains one of the TEXTs (and the reference row)")
    parser.add_argument("--trace", action="store_true",
                        help="also show each pipeline thread's time per frame (HCLT_TRACE=1)")
    parser.add_argument("--before", default=None, metavar="DIR",
                        help="also run every row with PYTHONPATH=DIR (another hclt checkout), interleaved")
    parser.add_argument("--json", type=Path, default=None, help="also write every run's numbers here")
    args = parser.parse_args()
    global TRACE
    TRACE = args.trace
    heights = [int(h) for h in args.heights.split(",")]
    only = args.only.split(",") if args.only else None
    rows = tuple(r for r in ROWS if only is None or any(t in r.label for t in only) or r.label == REFERENCE)
    live_rows = tuple(r for r in LIVE_ROWS if args.live and (only is None or any(t in r.label for t in only)))
    variants: tuple[tuple[str, str | None], ...] = (("", None), *(((BEFORE, args.before),) if args.before else ()))
    console = Console()
    cores = os.cpu_count() or 1
    runs: dict[tuple[int, str], list[dict[str, Any]]] = {}
    decode: dict[int, list[float]] = {}
    with tempfile.TemporaryDirectory(prefix="hclt-throughput-") as tmp:
        clips = {h: Path(tmp) / f"clip{h}.mp4" for h in heights}
        boxes = {h: make_clip(args.data_root / args.sequence, args.frames, h, clips[h]) for h in heights}
        columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
        with Progress(*columns, console=console) as progress:
            task = progress.add_task("runs", total=args.repeats * len(heights)
                                     * (len(variants) * len(rows) + len(live_rows) + 1))
            for _ in range(args.repeats):
                for h in heights:
                    decode.setdefault(h, []).append(decode_fps(clips[h]))
                    progress.advance(task)
                    for row in rows:
                        for suffix, pythonpath in variants:
                            progress.update(task, description=f"{h}p {row.label}{suffix}")
                            runs.setdefault((h, row.label + suffix), []).append(
                                track(clips[h], boxes[h], args.rd, row, Path(tmp) / "out", pythonpath=pythonpath))
                            progress.advance(task)
                    for row in live_rows:
                        progress.update(task, description=f"{h}p {row.label}")
                        runs.setdefault((h, row.label), []).append(
                            serve_and_track(clips[h], boxes[h], args.rd, row, Path(tmp) / "out"))
                        progress.advance(task)
    for h in heights:
        table = Table(title=f"{h}p, {args.frames} frames, RD {args.rd}, {cores} cores "
                            f"(median of {args.repeats})")
        for name in ("row", "pipeline FPS", "× reference", "tracker FPS", "CPU ms / frame", "CPU ceiling FPS",
                     "ceiling × reference", "× ceiling", "MP4 KB / frame", "MCAP KB / frame", "MCAP / MP4",
                     "images dropped", "rate drops / received", *(("× before",) if args.before else ())):
            table.add_column(name, justify="left" if name == "row" else "right", overflow="fold")
        table.add_row("decode only", f"{statistics.median(decode[h]):.0f}")
        references = {suffix: statistics.median(r["pipeline"] for r in runs[(h, REFERENCE + suffix)])
                      for suffix, _ in variants}
        labelled = [(row.label + suffix, row, suffix) for row in rows for suffix, _ in variants]
        for label, row, suffix in labelled + [(row.label, row, "") for row in live_rows]:
            rs, reference = runs[(h, label)], references[suffix]
            pipeline, cpu = statistics.median(r["pipeline"] for r in rs), statistics.median(r["cpu_ms"] for r in rs)
            mp4, mcap = (statistics.median(r[k] for r in rs) / 1024 for k in ("mp4_bytes", "mcap_bytes"))
            ceiling = cores * 1000 / cpu
            live = row in LIVE_ROWS
            before = runs.get((h, label + BEFORE)) if args.before and not suffix else None
            versus = (f"{pipeline / statistics.median(r['pipeline'] for r in before):.2f}",) if before else ()
            table.add_row(label, f"{pipeline:.0f}", "" if live else f"{pipeline / reference:.2f}",
                          f"{statistics.median(r['tracker'] for r in rs):.0f}", f"{cpu:.1f}", f"{ceiling:.0f}",
                          "" if live else f"{ceiling / reference:.2f}", f"{pipeline / ceiling:.2f}",
                          f"{mp4:.1f}" if mp4 else "", f"{mcap:.1f}" if mcap else "",
                          f"{mcap / mp4:.2f}" if mp4 and mcap else "", f"{sum(r['dropped'] for r in rs):.0f}",
                          f"{sum(r['rate_drops'] for r in rs):.0f} / {sum(r['received'] for r in rs):.0f}"
                          if live else "", *versus)
        console.print(table)
        for row in rows + live_rows:
            rs = runs[(h, row.label)]
            if all("trace" in r for r in rs):
                console.print(trace_table(f"{h}p {row.label}: each thread's time per frame (median)", rs))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"rd": args.rd, "frames": args.frames, "cores": cores, "decode_fps": decode,
                                         "runs": {f"{h}p {label}": rs for (h, label), rs in runs.items()}},
                                        indent=2, allow_nan=False))


if __name__ == "__main__":
    main()
