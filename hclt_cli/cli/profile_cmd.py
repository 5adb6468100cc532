"""``hclt profile``: how fast a device profile runs here, stage by stage, and honestly so.

``--list`` shows the profiles. ``--device NAME [SOURCE]`` runs the real loop of
``hclt track`` — same source, sampler, tracker and sinks, the annotated video and the CSV
included, because drawing and writing are stages a user pays for — on SOURCE or the
built-in sample, and reports every stage (:mod:`hclt_cli.device.profiling`).

The mode (:mod:`hclt_cli.device.mode`) decides what the numbers may be called:

* **board**: an RK3588 whose NPU starts. Everything is measured, the loop is pinned to
  the A76 cluster, the board's SDK, clocks, governors and temperatures are recorded,
  and ``--save-calibration`` stores the reference kernels and NPU latencies.
* **host**: anywhere else. The same loop is measured here with the profile's thread
  budget (an ``rknn`` RD on onnxruntime); a profile made for the RK3588 gets an estimate
  column, from the public factor band or from ``--calibration`` of the user's board.

``--save-calibration`` is refused in host mode: a calibration measured on a host would
be a host number passed off as a board's.
"""

from __future__ import annotations

import os
import sys
from contextlib import closing
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, cast

import click
from rich.console import Console

from hclt_cli.cli import run_setup
from hclt_cli.cli.options import model_dir_option
from hclt_cli.cli.profile_view import ProfileResult, profiles_table
from hclt_cli.cli.signals import SIGNAL_EXIT, GracefulStop
from hclt_cli.device.calibration import Calibration, load_calibration
from hclt_cli.device.calibration import save_calibration as write_calibration
from hclt_cli.device.estimate import Estimator, calibrated_estimator, default_estimator
from hclt_cli.device.kernels import run_reference_kernels
from hclt_cli.device.mode import (
    ModeDecision,
    RequestedMode,
    detect_mode,
    resolve_mode,
    runtime_for_mode,
)
from hclt_cli.device.probe import DeviceInfo, probe_device
from hclt_cli.device.profiling import (
    DrawClock,
    StageClock,
    StageSplit,
    a76_cpus,
    detector_costs,
    rd_npu_check,
    reference_backbone,
    rknn_sdk_version,
    stage_samples,
)
from hclt_cli.device.report import assemble_report
from hclt_cli.errors import HcltError, InputError, RunFailed
from hclt_cli.eval.datasets import read_ground_truth
from hclt_cli.geometry import Box
from hclt_cli.io.atomic import check_can_write
from hclt_cli.io.fps_report import RecordSummary
from hclt_cli.io.json_out import write_json
from hclt_cli.io.mcap_images import McapImages
from hclt_cli.io.sink import Sink
from hclt_cli.io.sources import check_names_something
from hclt_cli.io.video_sink import AnnotatedVideoSink
from hclt_cli.params import HCLTParams, Profile, builtin_profiles, load_profile
from hclt_cli.runner import Outputs, Run, RunHooks, RunPlan
from hclt_cli.runtime.config import RuntimeConfig
from hclt_cli.trackers import TrackerBuilder

SAMPLE = Path(__file__).resolve().parents[2] / "samples" / "synthetic" / "clip.mp4"
"""The built-in sample: hclt's synthetic clip, with its ground truth beside it. It ships
with a source checkout, not with the wheel."""

SCHEDULE = ("the frame estimate keeps this run's RD/FD schedule (on the board the switch "
            "would adapt it to the board's own detector times)")

LIVE_FRAMES = 300
"""Frames profiled on live input when ``--frames`` is not given (a camera never ends)."""


@click.command()
@click.argument("source", required=False)
@click.option("--list", "list_profiles", is_flag=True,
              help="List the profiles (built-in, plus --device FILE.toml) and exit.")
@click.option("--device", default=None, help="Device profile: pc, rk3588, or a .toml file.")
@click.option("--mode", "requested_mode", type=click.Choice(["auto", "host", "board"]),
              default="auto", show_default=True,
              help="board: measure on this RK3588 (fails elsewhere); host: measure here and "
              "estimate the board; auto: detect.")
@click.option("--frames", "max_frames", type=click.IntRange(min=1), default=None,
              help=f"Profile at most N tracked frames (default: a whole file; {LIVE_FRAMES} "
              "on live input).")
@click.option("--init", "init_box", metavar="X,Y,W,H",
              help="Target box on the first frame (default for the sample: its ground truth).")
@click.option("--init-from", type=click.Path(path_type=Path),
              help="Take the box from the first line of an OTB/VOT ground-truth file.")
@click.option("--out", "out_dir", type=click.Path(path_type=Path, file_okay=False), default=None,
              help="Keep the annotated video and CSV here (default: a temporary folder, removed).")
@click.option("--json", "json_path", type=click.Path(path_type=Path), default=None,
              help="Also save the report as JSON here.")
@click.option("--save-calibration", type=click.Path(path_type=Path), default=None,
              help="Board mode: save this board's reference kernels and NPU latencies here.")
@click.option("--calibration", type=click.Path(path_type=Path), default=None,
              help="Host mode: estimate from this board calibration (from --save-calibration).")
@model_dir_option
def profile(source: str | None, list_profiles: bool, device: str | None, requested_mode: str,
            max_frames: int | None, init_box: str | None, init_from: Path | None,
            out_dir: Path | None, json_path: Path | None, save_calibration: Path | None,
            calibration: Path | None, model_dir: Path | None) -> None:
    """Per-stage latency and FPS of a device profile on SOURCE (a video, image folder or
    camera; default: the built-in sample), measured on this machine and labelled as such."""
    console = Console(width=None if sys.stdout.isatty() else 200)
    if list_profiles:
        extra = [load_profile(device)] if device and device not in builtin_profiles() else []
        console.print(profiles_table([*map(load_profile, sorted(builtin_profiles())), *extra]))
        return
    if device is None:
        raise InputError("give a profile with --device NAME (pc, rk3588 or a .toml file), "
                         "or --list")
    if save_calibration and calibration:
        raise InputError("--save-calibration (a board run) and --calibration (a host run) "
                         "exclude each other")
    prof = load_profile(device)
    spec, box = _source_and_box(source, init_box, init_from)
    builder = TrackerBuilder(model_dir)
    # Decoding and sinks stay on the tracking thread (no read-ahead, no sink threads): the
    # stage split adds up each frame's stages, which threads would overlap.
    plan = RunPlan(spec, prof.params(), builder, prof.name, [box], explicit=frozenset(prof.overrides),
                   outputs=Outputs(out_dir, mcap=None, images=McapImages("off"), threads=False), read_ahead=False,
                   limit=max_frames, limit_text=f"--frames {max_frames}", every_value=True)
    plan.refuse_collisions(
        [(what, path) for what, path in (("the --device profile", prof.path), ("the --init-from file", init_from),
                                         ("the --calibration file", calibration)) if path is not None],
        [(what, path) for what, path in (("--json", json_path), ("--save-calibration", save_calibration))
         if path is not None])
    for what, path in (("--json", json_path), ("--save-calibration", save_calibration)):
        if path is not None:
            check_can_write(path, what)
    info = probe_device()
    detected = detect_mode(info, rd_npu_check(prof.params(), builder.store))
    decision = resolve_mode(cast(RequestedMode, requested_mode), detected)
    _check_calibration_flags(decision, save_calibration, calibration)
    board = load_calibration(calibration) if calibration else None
    if decision.mode == "board" and (a76 := a76_cpus(info)):
        os.sched_setaffinity(0, a76)

    run = _measure(replace(plan, runtime=runtime_for_mode(prof.params().runtime.config(), decision.mode)),
                   decision, info)
    estimator, basis, notes = _estimator(decision, prof, builder, board, calibration)
    report = assemble_report(run.split.stages, mode=decision.mode, frame_samples_s=run.frame_s,
                             estimator=estimator)
    result = ProfileResult(
        profile=prof, params=run.params, runtime=run.runtime, decision=decision,
        requested_mode=requested_mode, device=run.device,
        cpus=tuple(sorted(os.sched_getaffinity(0))), load=os.getloadavg()[0], source=run.source,
        live=run.live, report=report, not_run=run.split.not_run, summary=run.summary,
        end_reason=run.end_reason, sampler=run.sampler, estimate_basis=basis,
        outputs=run.outputs, notes=notes)
    earlier = [p for p in (json_path, save_calibration) if p is not None and os.path.isfile(p)]
    if save_calibration is not None:
        kernels = run_reference_kernels(reference_backbone(builder.store()))
        write_calibration(Calibration(kernels, report.npu_medians(), run.device.as_dict(),
                                      prof.name, detector_ms=run.detector_ms), save_calibration)
    if json_path is not None:
        write_json(json_path, result.as_dict())
    run_setup.announce_replaced(Console(stderr=True), earlier)
    result.print(console)
    if run.signal is not None:
        raise click.exceptions.Exit(SIGNAL_EXIT.get(run.signal, 1))


@dataclass(frozen=True)
class MeasuredRun:
    """What the timed loop left: its stages and frame times, and the context they need."""

    params: HCLTParams
    """The profile's parameters as run (live input turns camera motion on)."""
    runtime: RuntimeConfig
    device: DeviceInfo
    """The probe's facts, with the RKNN SDK version once a board's sessions are open."""
    source: str
    live: bool
    split: StageSplit
    frame_s: list[float]
    summary: RecordSummary
    sampler: dict[str, Any] | None
    end_reason: str
    outputs: str
    signal: str | None
    """The signal that ended the run early, if one did."""
    detector_ms: dict[str, float]
    """Median cost per detector call and per loop step (:func:`detector_costs`)."""


def _source_and_box(source: str | None, init_box: str | None,
                    init_from: Path | None) -> tuple[str, Box]:
    """SOURCE and its init box, or the built-in sample and its ground truth."""
    if source is not None:
        check_names_something(source)
        return source, run_setup.init_box(init_box, init_from)
    if not SAMPLE.is_file():
        raise InputError(f"no SOURCE given and the built-in sample {SAMPLE} is not there (it "
                         "comes with a source checkout of hclt): give a video, folder or camera")
    if init_box or init_from:
        return str(SAMPLE), run_setup.init_box(init_box, init_from)
    first = read_ground_truth(SAMPLE.with_name("groundtruth_rect.txt"))[0]
    assert first is not None, "the sample's target is visible on its first frame"
    return str(SAMPLE), first


def _check_calibration_flags(decision: ModeDecision, save: Path | None, use: Path | None) -> None:
    if decision.mode == "host" and save:
        raise InputError("--save-calibration needs board mode (an RK3588 whose NPU starts): a "
                         "calibration measured on a host would pass host numbers off as a board's")
    if decision.mode == "board" and use:
        raise InputError("--calibration is for host mode: on the board every stage is measured")


def _measure(plan: RunPlan, decision: ModeDecision, info: DeviceInfo) -> MeasuredRun:
    """The run of ``hclt track`` (:mod:`hclt_cli.runner`) — source, sampler, tracker, video
    and CSV sinks — under the stage clock after the init frame."""
    hooks = _ProfileHooks()
    run = Run(plan, hooks)
    stderr = Console(stderr=True)
    with closing(iter(run)) as records:
        next(records)  # the init frame, which the profile leaves out
        assert run.source is not None and run.runtime is not None and run.stopper is not None
        if decision.mode == "board":
            info = replace(info, rknn_sdk=rknn_sdk_version(run.tracker.rd))
        stderr.print(f"profiling {plan.profile} in {decision.mode} mode on {run.source.description}",
                     style="dim", highlight=False)
        try:
            for _ in run_setup.progress(stderr, run, records):
                pass
        except HcltError as err:  # part-way: the run's outputs are kept, as for hclt track
            raise RunFailed(str(err)) from err
    stats, clock, draw = run.stats, hooks.clock, hooks.draw
    if stats.frames == 0:
        raise InputError(f"{plan.source}: no frame after the first, nothing to profile")
    assert clock is not None and draw is not None and isinstance(run.summary, RecordSummary)
    split = stage_samples(stats, clock.steps, draw.draw_s,
                          rd_where="npu" if run.params.runtime.backend == "rknn" else "cpu",
                          camera_motion=run.params.observer.camera_motion)
    return MeasuredRun(
        run.params, run.runtime, info, run.source.description, run.source.live, split,
        [ms / 1000.0 for ms in stats.frame_ms], run.summary,
        run.sampler.report() if run.sampler is not None else None,
        stats.end_reason,
        _kept(plan),
        run.stopper.cause,
        detector_costs(clock.steps, run.params.runtime.rd, run.params.runtime.fd))


def _kept(plan: RunPlan) -> str:
    """Where the run's video and CSV are."""
    folder = plan.outputs.folder if plan.outputs is not None else None
    return str(folder) if folder else "video and CSV written to a temporary folder, then removed (--out keeps them)"


class _ProfileHooks(RunHooks):
    """What ``hclt profile`` adds to the run: Ctrl-C and SIGTERM, a frame limit on live
    input, and clocks on the tracker's parts and on the video's drawing."""

    def __init__(self) -> None:
        self.clock: StageClock | None = None
        self.draw: DrawClock | None = None

    def opened(self, run: Run, note: str | None) -> None:
        assert run.source is not None
        if run.limit is None and run.source.live:  # a camera never ends
            run.limit, run.limit_text = LIVE_FRAMES, f"--frames {LIVE_FRAMES}"

    def stopper(self, run: Run) -> GracefulStop:
        assert run.source is not None
        return GracefulStop(on_stop=run.source.stop)

    def ready(self, run: Run) -> None:
        run_setup.announce_replaced(Console(stderr=True), run.replaced)

    def sinks(self, run: Run, sinks: list[Sink[Any]]) -> list[Sink[Any]]:
        self.draw = next(DrawClock(s) for s in sinks if isinstance(s, AnnotatedVideoSink))
        return [self.draw if isinstance(s, AnnotatedVideoSink) else s for s in sinks]

    def stepper(self, run: Run, tracker: Any) -> StageClock:
        """The tracker under the stage clock from the first tracked frame on: the init
        frame (template embedding, the switch's seed timings, its drawing) is not a
        tracked frame and stays out of the profile."""
        assert self.draw is not None
        self.draw.draw_s.clear()
        self.clock = StageClock(tracker)
        return self.clock


def _estimator(decision: ModeDecision, prof: Profile, builder: TrackerBuilder,
               board: Calibration | None,
               path: Path | None) -> tuple[Estimator | None, str | None, tuple[str, ...]]:
    """(estimator, what it rests on, notes): the user's board calibration when given, the
    public band for a profile made for the RK3588, nothing otherwise (a host number is
    already the answer for a profile made for hosts)."""
    if decision.mode == "board":
        return None, None, ()
    if board is not None and path is not None:
        host_kernels = run_reference_kernels(reference_backbone(builder.store()))
        notes: tuple[str, ...] = ()
        if board.profile != prof.name:
            notes = (f"note: the calibration's NPU latencies were measured with profile "
                     f"{board.profile}, this run is {prof.name}",)
        return (calibrated_estimator(board, host_kernels, path),
                f"the board calibration {path} ({board.date}): per-kernel board/host ratios "
                f"of the reference kernels, NPU stages as that board measured them; {SCHEDULE}",
                notes)
    if prof.params().runtime.backend == "rknn":
        return (default_estimator("A76"),
                "one RK3588 Cortex-A76 core per CPU stage, host time × the ncnn benchmark band; "
                f"NPU stages are unavailable off-board without --calibration; {SCHEDULE}", ())
    return None, None, ()
