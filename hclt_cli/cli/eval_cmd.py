"""``hclt eval``: one-pass benchmark evaluation of trackers on a dataset root.

Wiring and presentation only: sequences come from :mod:`hclt_cli.eval.datasets`, runs
from :mod:`hclt_cli.eval.runner` (results cached per tracker and sequence), scores from
:mod:`hclt_cli.eval.report`, plots from :mod:`hclt_cli.eval.plots`.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import click
import numpy as np
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from hclt_cli.cli.options import model_dir_option
from hclt_cli.cli.signals import stopped_by_signals
from hclt_cli.device.calibration import load_calibration
from hclt_cli.device.here import runtime_for_here
from hclt_cli.errors import ConfigError, DatasetError, InputError
from hclt_cli.eval.datasets import BENCHMARKS, find_sequences
from hclt_cli.eval.datasets import Sequence as EvalSequence
from hclt_cli.eval.folder_lock import folders_locked
from hclt_cli.eval.longterm import CONVENTIONS as LT_CONVENTIONS
from hclt_cli.eval.longterm import LongTermReport, outcomes_report, scoreable, sequence_outcomes
from hclt_cli.eval.longterm_plots import plot_longterm
from hclt_cli.eval.plots import plot_success_precision
from hclt_cli.eval.realtime import RealtimeSetting, parse_realtime
from hclt_cli.eval.realtime_report import realtime_section
from hclt_cli.eval.redetection import CONVENTIONS as REDETECTION_CONVENTIONS
from hclt_cli.eval.redetection import RedetectionReport, redetection_report
from hclt_cli.eval.report import TrackerReport, analyse, report_dict, write_report
from hclt_cli.eval.report_slot import report_slot
from hclt_cli.eval.results import safe_name
from hclt_cli.eval.runner import EvalSetup, Job, mark_configs, pending_jobs, replaced_configs, run_jobs
from hclt_cli.eval.step_costs import step_costs
from hclt_cli.params import at_frame_rate, load_profile, parse_assignments, search_inline
from hclt_cli.sparse import is_sparse, parse_sparse_name
from hclt_cli.trackers import HYBRID_PREFIX, TrackerBuilder, split_tracker_list, tracker_names

DATA_ROOT_ENV = "HCLT_DATA_ROOT"


@click.command("eval")
@click.option("--dataset", "dataset", type=click.Choice(sorted(BENCHMARKS), case_sensitive=False), default="otb",
              show_default=True,
              help="Benchmark whose conventions apply (OTB-100 quirks for otb).")
@click.option("--root", type=click.Path(path_type=Path), envvar=DATA_ROOT_ENV, show_envvar=True,
              help="Dataset root: sequences of OTB and VOT layout, in nested folders.")
@click.option("--trackers", default="kcf,nanotrack-v3,hclt:nanotrack-v3", show_default=True,
              help="Comma-separated tracker names (see --list); hclt:<rd>[name=value,...] sets a variant's parameters.")
@click.option("--sequences", default=None, help="Only these sequences (comma-separated names).")
@click.option("--jobs", "-j", type=click.IntRange(min=1), default=1, show_default=True,
              help="Sequences tracked in parallel; the thread budget is split between them.")
@click.option("--engine", type=click.Choice(["local", "ray"]), default="local", show_default=True,
              help="local: a process pool on this machine (--jobs). ray: each job a Ray task, on the cluster at "
                   "--address or on a local Ray instance with --jobs CPUs (pip install 'hclt[ray]'); the dataset "
                   "root and models must be at the same path on every node.")
@click.option("--address", default=None, metavar="HOST:PORT",
              help="With --engine ray: the running Ray cluster to use (as for `ray start --address`).")
@click.option("--results", "results_dir", type=click.Path(path_type=Path), default=Path("results"),
              show_default=True,
              help="Where per-sequence results, report.json and plots go (report-2.json and so on for "
                   "another selection of trackers, sequences or settings, so that no report is replaced).")
@click.option("--device", "device", default="pc", show_default=True,
              help="Device profile for hclt:* trackers and thread budgets (pc, rk3588, or a .toml path).")
@click.option("--param", "params", multiple=True, metavar="NAME=VALUE",
              help="Override an HCLT parameter for every hclt:* tracker (repeatable).")
@click.option("--calibration", type=click.Path(path_type=Path, dir_okay=False), default=None,
              help="A board's calibration file (hclt profile --save-calibration): its detector costs drive "
                   "the modelled scheduling clock, so hybrids schedule as on that board.")
@click.option("--realtime", "realtime", default=None, metavar="FPS|native",
              help="Score as a camera would feed the tracker: frame i arrives at i/FPS (native: each sequence's "
                   "own rate), a free tracker takes it, and frames that arrive while it is busy are answered with "
                   "its last box (VOT-RT's rule). Step costs are modelled (the --device profile's [costs], or "
                   "--calibration), so the result is the same on any machine and load; results go to "
                   "<results>/realtime/<setting>-<device>/.")
@click.option("--grace", type=click.IntRange(min=0), default=0, show_default=True,
              help="With --realtime: the first N late steps (the init included) are forgiven, as VOT's "
                   "realtime grace forgives a tracker's start-up.")
@click.option("--rerun", is_flag=True, help="Run again even where results exist.")
@click.option("--per-sequence", is_flag=True, help="Also print a per-sequence AUC table.")
@click.option("--plots/--no-plots", default=True, show_default=True, help="Write success.png and precision.png.")
@click.option("--longterm", is_flag=True,
              help="Also score long-term tracking: VOT-LT precision/recall/F over the trackers' confidences, "
                   "and the confidence as a failure detector (ROC/PR).")
@click.option("--list", "list_trackers", is_flag=True, help="List tracker names and exit.")
@model_dir_option
def eval_(dataset: str, root: Path | None, trackers: str, sequences: str | None, jobs: int, engine: str,
          address: str | None, results_dir: Path,
          device: str, params: tuple[str, ...], calibration: Path | None, realtime: str | None, grace: int,
          rerun: bool, per_sequence: bool, plots: bool, longterm: bool, list_trackers: bool,
          model_dir: Path | None) -> None:
    """Evaluate trackers on every sequence below a dataset root (one-pass, from the first
    ground-truth box) and report success AUC, precision and speed."""
    console = Console(width=None if sys.stdout.isatty() else 160)
    if list_trackers:
        _print_tracker_list(console)
        return
    names = split_tracker_list(trackers)
    if not names:
        raise ConfigError("--trackers is empty")
    if root is None:
        raise InputError(f"no dataset root: pass --root PATH or set {DATA_ROOT_ENV}")
    if address is not None and engine != "ray":
        raise InputError("--address is for --engine ray")
    if grace and realtime is None:
        raise InputError("--grace is for --realtime")
    setting = parse_realtime(realtime, grace) if realtime is not None else None
    if engine == "ray":  # the workers may run elsewhere: every path they read must be absolute
        from hclt_cli.eval.ray_engine import probe, require_ray

        require_ray()
        if address is not None:
            probe(address)
        root, model_dir = root.resolve(), model_dir.resolve() if model_dir else None
    profile = load_profile(device)
    overrides = search_inline(parse_assignments(params))  # an evaluation must be reproducible
    if setting is not None:  # the hybrids aim at the camera's rate, unless told another
        aimed = at_frame_rate(overrides, setting.fps)
        if aimed != overrides and any(n.startswith(HYBRID_PREFIX) for n in names):
            console.print(f"[yellow]note:[/] the hybrids aim at the camera's {setting.fps:g} FPS "
                          f"(switching.f_target={setting.fps:g}; --param f_target=N for another)")
        overrides = aimed
    if calibration is not None:
        load_calibration(calibration)  # a bad file is one line now, used or not
    builder = TrackerBuilder(model_dir, device, tuple(overrides.items()), calibration)
    runtime, note = runtime_for_here(profile.params(overrides))
    if note:
        console.print(f"[yellow]note:[/] {note}")
    # before the models load: a tracker --realtime cannot score is refused at once
    costs = {n: step_costs(n, builder) for n in names} if setting is not None else {}
    builder.check(names, runtime)

    seqs = find_sequences(root, dataset, sequences)
    inside = next((s for s in seqs if results_dir.resolve().is_relative_to(s.path.resolve())), None)
    if inside is not None:
        raise InputError(f"--results {results_dir} lies in the folder of sequence {inside.name}: its plots and "
                         "reports would be read as frames; give a folder outside the sequences")
    if setting is not None:
        results_dir = results_dir / "realtime" / f"{setting.label}-{profile.name}"
    setup = EvalSetup(dataset, results_dir, builder, runtime, setting)
    scored_longterm = longterm or setting is not None
    lt_seqs = _longterm_sequences(seqs, console) if scored_longterm else []  # before any run
    folders = [results_dir / dataset / safe_name(n) for n in names]
    with folders_locked(folders, lambda folder, holder: click.echo(
            f"hclt eval: waiting for {holder}, which is writing {folder}", err=True)):
        todo, done = pending_jobs(names, seqs, setup, rerun=rerun)
        for name, differs in replaced_configs(names, setup).items():
            shown = ", ".join(differs[:4]) + (f" and {len(differs) - 4} more" if len(differs) > 4 else "")
            console.print(f"[yellow]note:[/] {results_dir / dataset / safe_name(name)} holds {name}'s results of "
                          f"another configuration ({shown}); they are run again and replaced: give another "
                          "--results to keep both", highlight=False, soft_wrap=True)
        console.print(f"[bold]{len(seqs)}[/] sequences, [bold]{len(names)}[/] trackers, "
                      f"{len(done)} runs cached, {len(todo)} to run (results in {results_dir / dataset})")
        mark_configs(names, setup)
        _run_with_progress(todo, setup, jobs, console, engine, address)

        reports = [analyse(n, seqs, results_dir, dataset) for n in names]
        extra = {"device": profile.name, "params_override": overrides,
                 "hybrid_params": {n: builder.hybrid_params(n).as_dict() for n in names if n.startswith(HYBRID_PREFIX)}}
        outcomes = {rep.name: sequence_outcomes(rep.results, lt_seqs) for rep in reports} if scored_longterm else {}
        lt_reports = {name: outcomes_report(o) for name, o in outcomes.items()}
        if setting is not None:
            extra["realtime"] = realtime_section(setting, reports, lt_reports, costs, seqs, dataset,
                                                 profile.name, calibration)
        if longterm:
            redetection = {name: redetection_report(o, lt_reports[name].overall.tau) for name, o in outcomes.items()}
            extra["longterm"] = {"conventions": {**LT_CONVENTIONS, **REDETECTION_CONVENTIONS},
                                 **{n: {**lt.as_dict(), "redetection": redetection[n].as_dict()}
                                    for n, lt in lt_reports.items()}}
        selection = {"trackers": sorted(set(names)), "sequences": sorted(s.name for s in seqs),
                     "device": profile.name, "params_override": overrides, "longterm": longterm,
                     "realtime": setting.label if setting is not None else None,
                     "calibration": str(calibration) if calibration is not None else None}
        folder = results_dir / dataset
        with folders_locked([folder], lambda _folder, holder: click.echo(
                f"hclt eval: waiting for {holder}, which is writing a report in {folder}", err=True)):
            slot = report_slot(folder, selection)
            write_report(slot.report, report_dict(reports, dataset=dataset, root=root,
                                                  extra={"selection": selection, **extra}))
            _print_summary(console, reports, per_sequence)
            if setting is not None:
                _print_realtime(console, setting, reports, lt_reports, profile.name, calibration)
            _print_hybrid_comparison(console, reports, builder)
            if longterm:
                _print_longterm(console, lt_reports)
                _print_redetection(console, redetection)
            if plots:
                title = f"{dataset} ({len(seqs)} sequences)"
                if setting is not None:
                    title += f", real time {setting.label}, {profile.name}"
                paths = plot_success_precision(reports, folder, title=title, suffix=slot.suffix)
                if longterm:
                    paths += plot_longterm(lt_reports, folder, title=title, suffix=slot.suffix)
                console.print("plots: " + ", ".join(str(p) for p in paths))
        if slot.suffix:
            console.print(f"[yellow]note:[/] {folder / 'report.json'} holds another selection of trackers, "
                          "sequences or settings; it is kept, and this one has names of its own")
        console.print(f"report: {slot.report}")


def _longterm_sequences(seqs: list[EvalSequence], console: Console) -> list[EvalSequence]:
    """The sequences the long-term measures can score (:func:`scoreable`); the others are
    left out of them, and the user is told. With none left there is nothing to score."""
    scored = scoreable(seqs)
    left = [s.name for s in seqs if s not in scored]
    if not scored:
        raise DatasetError(f"the long-term and real-time measures need a sequence whose target shows after its "
                           f"first frame, and none of the {len(seqs)} here does")
    if left:
        console.print(f"[yellow]note:[/] the long-term measures leave out {', '.join(left)}: no frame after the "
                      "first shows the target")
    return scored


def _run_with_progress(todo: list[Job], setup: EvalSetup, jobs: int, console: Console, engine: str,
                       address: str | None) -> None:
    if not todo:
        return
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    quiet = not console.is_terminal and "CI" in os.environ
    with Progress(*columns, console=console, transient=False, disable=quiet) as bar:
        tasks = {}
        for name in dict.fromkeys(j.tracker for j in todo):
            total = sum(len(j.sequence.frames) for j in todo if j.tracker == name)
            tasks[name] = bar.add_task(escape(name), total=total)
        def advance(job: Job, frames: int) -> None:
            bar.advance(tasks[job.tracker], frames)

        with stopped_by_signals("finished sequences are kept, the same command runs the rest"):
            if engine == "ray":
                from hclt_cli.eval.ray_engine import run_jobs_on_ray

                run_jobs_on_ray(todo, setup, advance, address=address, workers=jobs,
                                announce=lambda line: console.print(line, highlight=False))
            else:
                run_jobs(todo, setup, jobs, advance)


def _print_summary(console: Console, reports: list[TrackerReport], per_sequence: bool) -> None:
    table = Table(title="One-pass evaluation (sequence-mean; pooled AUC in brackets)")
    for col in ("tracker", "AUC", "precision@20", "norm. prec.", "tracker FPS", "frame FPS", "p95 ms"):
        table.add_column(col, justify="left" if col == "tracker" else "right")
    for rep in sorted(reports, key=lambda r: -r.metrics.sequence_mean.auc):
        m = rep.metrics
        table.add_row(escape(rep.name), f"{m.sequence_mean.auc:.3f} ({m.frame_pooled.auc:.3f})",
                      f"{m.sequence_mean.precision:.3f}", f"{m.sequence_mean.norm_precision:.3f}",
                      f"{rep.tracking_fps:.1f}", f"{rep.frame_fps:.1f}", f"{rep.per_frame_ms(95):.2f}")
    console.print(table)
    if per_sequence:
        seq_table = Table(title="AUC per sequence")
        seq_table.add_column("sequence")
        for rep in reports:
            seq_table.add_column(escape(rep.name), justify="right")
        for i, seq in enumerate(reports[0].metrics.sequences):
            seq_table.add_row(seq.name, *(f"{rep.metrics.sequences[i].auc:.3f}" for rep in reports))
        console.print(seq_table)


def _print_realtime(console: Console, setting: RealtimeSetting, reports: list[TrackerReport],
                    longterm: dict[str, LongTermReport], device: str, calibration: Path | None) -> None:
    """Per tracker: the frames it took and missed, its modelled step time, and its scores
    over every frame, stale ones included."""
    rate = "each sequence's own rate" if setting.fps is None else f"{setting.fps:g} FPS"
    costs = f"{device} costs" + (f" with {calibration.name}" if calibration is not None else "")
    table = Table(title=f"Real time at {rate} ({costs}, modelled; grace {setting.grace}): every frame scored, "
                        "missed ones with the last box")
    for col in ("tracker", "frames taken", "missed", "AUC", "precision@20", "LT F", "modelled ms p50 / p95"):
        table.add_column(col, justify="left" if col == "tracker" else "right")
    for rep in sorted(reports, key=lambda r: -r.metrics.sequence_mean.auc):
        total = rep.frames + rep.missed
        modelled = rep.modelled_ms()
        ms = "—" if not modelled.size else f"{np.median(modelled):.2f} / {np.percentile(modelled, 95):.2f}"
        table.add_row(escape(rep.name), str(rep.frames), f"{rep.missed} ({rep.missed / total:.0%})" if total else "0",
                      f"{rep.metrics.sequence_mean.auc:.3f}", f"{rep.metrics.sequence_mean.precision:.3f}",
                      f"{longterm[rep.name].overall.f_score:.3f}", ms)
    console.print(table)


def _print_hybrid_comparison(console: Console, reports: list[TrackerReport], builder: TrackerBuilder) -> None:
    """The paper's Table 4 shape: each base RD beside its hybrids, with the speed-up and
    the RD calls each hybrid made per frame (every cause), then those calls by cause."""
    by_name = {r.name: r for r in reports}
    rows = []
    for rep in reports:
        if rep.name.startswith(HYBRID_PREFIX) or is_sparse(rep.name):
            base = by_name.get(builder.detectors_of(rep.name)[0])
            if base is not None:
                rows.append((base, rep))
    if not rows:
        return
    table = Table(title="Base tracker vs hybrid (paper Table 4 shape)")
    for col in ("base", "AUC", "prec.", "FPS", "hybrid", "AUC", "prec.", "FPS", "ΔAUC", "speed-up", "RD frames",
                "RD calls/frame"):
        table.add_column(col, justify="left" if col in ("base", "hybrid") else "right")
    for base, hyb in rows:
        b, h = base.metrics.sequence_mean, hyb.metrics.sequence_mean
        share = _rd_share(hyb)
        calls = hyb.calls_per_frame()
        table.add_row(escape(base.name), f"{b.auc:.3f}", f"{b.precision:.3f}", f"{base.tracking_fps:.0f}",
                      escape(hyb.name), f"{h.auc:.3f}", f"{h.precision:.3f}", f"{hyb.tracking_fps:.0f}",
                      f"{h.auc - b.auc:+.3f}", f"{hyb.tracking_fps / base.tracking_fps:.2f}×",
                      "—" if share is None else f"{share:.0%}", "—" if calls is None else f"{calls['rd_calls']:.3f}")
    console.print(table)
    _print_calls_by_cause(console, [hyb for _, hyb in rows if hyb.name.startswith(HYBRID_PREFIX)])


CAUSE_COLUMNS = (("schedule", "rd_schedule"), ("gate", "rd_gate"), ("doubt", "rd_doubt"), ("drift", "rd_drift"),
                 ("lost", "rd_lost"), ("recovery", "rd_recovery"), ("sweep", "rd_sweep"),
                 ("hand-over", "rd_handover"), ("refused", "rd_denied"), ("of them narrow", "rd_narrow"),
                 ("FD calls", "fd_calls"))


def _print_calls_by_cause(console: Console, hybrids: list[TrackerReport]) -> None:
    """Per hybrid, the RD calls per frame by what asked for them, the calls its budget
    refused, those of its calls over the RD's narrower region, and its FD calls per frame."""
    table = Table(title="RD calls per frame by cause (and refused by the budget)")
    table.add_column("hybrid")
    for title, _ in CAUSE_COLUMNS:
        table.add_column(title, justify="right")
    for hyb in hybrids:
        calls = hyb.calls_per_frame()
        if calls is not None:
            table.add_row(escape(hyb.name), *(f"{calls[key]:.3f}" for _, key in CAUSE_COLUMNS))
    console.print(table)


def _print_longterm(console: Console, reports: dict[str, LongTermReport]) -> None:
    table = Table(title="Long-term tracking (VOT-LT; confidence = Q_t for hclt, 0 while LOST) and the "
                        "confidence as a failure detector")
    for col in ("tracker", "F-score", "precision", "recall", "at τ", "ROC AUC", "PR AP"):
        table.add_column(col, justify="left" if col == "tracker" else "right")
    for name, lt in sorted(reports.items(), key=lambda kv: -kv[1].overall.f_score):
        row = lt.row()
        table.add_row(escape(name), f"{row['f_score']:.3f}", f"{row['precision']:.3f}", f"{row['recall']:.3f}",
                      f"{row['tau']:.2f}", f"{row['roc_auc']:.3f}", f"{row['average_precision']:.3f}")
    console.print(table)


def _print_redetection(console: Console, reports: dict[str, RedetectionReport]) -> None:
    if not any(r.absent_frames for r in reports.values()):
        console.print("No frame without the target: nothing to say about re-detection.")
        return
    n_returns = len(next(iter(reports.values())).returns)
    table = Table(title=f"Absence and re-detection ({n_returns} returns of the target after an absence)")
    for col in ("tracker", "absent frames flagged", "at τ", "re-found", "median frames to re-find"):
        table.add_column(col, justify="left" if col == "tracker" else "right")
    for name, r in sorted(reports.items(), key=lambda kv: -_or_minus(kv[1].refound_share)):
        table.add_row(escape(name), _pct(r.flagged_share), f"{r.tau:.2f}", _pct(r.refound_share),
                      "–" if math.isnan(r.median_frames_to_refind) else f"{r.median_frames_to_refind:.0f}")
    console.print(table)


def _or_minus(value: float) -> float:
    return -1.0 if math.isnan(value) else value


def _pct(value: float) -> str:
    return "–" if math.isnan(value) else f"{value:.0%}"


def _rd_share(rep: TrackerReport) -> float | None:
    """Share of RD frames, from the detector column the hybrid stores in its results (a
    ``skip:`` or ``interleave:`` baseline's is the share in its name)."""
    if is_sparse(rep.name):
        return parse_sparse_name(rep.name).share
    shares = [r.rd_frames for r in rep.results.values() if r.rd_frames is not None]
    frames = rep.frames
    return sum(shares) / frames if shares and frames else None


def _print_tracker_list(console: Console) -> None:
    table = Table(title="Trackers")
    table.add_column("name")
    table.add_column("what")
    for name, summary in tracker_names().items():
        table.add_row(escape(name), summary)
    table.add_row("hclt:<rd>[name=value,...]", "the hybrid closed loop with that RD (FD, profile and --param as given)")
    table.add_row("skip:<rd>[share=S]", "baseline: the RD on a share S of the frames, the last box held between")
    table.add_row("interleave:<rd>[share=S]", "baseline: the RD on a share S of the frames, KCF between, no loop")
    console.print(table)
