"""What ``hclt track`` and ``hclt profile`` share beyond their input and outputs
(:mod:`hclt_cli.io.frames`, :mod:`hclt_cli.io.outputs`), so that a profile measures exactly
the run a user gets: the init box from the command line and the progress-reporting run
loop."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import closing
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from hclt_cli.cli.signals import GracefulStop
from hclt_cli.errors import InputError
from hclt_cli.eval.datasets import read_ground_truth
from hclt_cli.geometry import Box, parse_box
from hclt_cli.loop.record import FrameRecord
from hclt_cli.loop.targets import FrameTargets
from hclt_cli.pipeline import RunStats, Sink, Stepper, track_frames


def init_box(text: str | None, path: Path | None) -> Box:
    if (text is None) == (path is None):
        raise InputError("give the target box with --init X,Y,W,H or --init-from GROUNDTRUTH_FILE")
    if text is not None:
        try:
            return parse_box(text)
        except ValueError as err:
            raise InputError(f"--init: {err}") from None
    assert path is not None
    if path.is_dir():
        raise InputError(f"--init-from: {path} is a folder; give its ground-truth file "
                         "(groundtruth_rect.txt or groundtruth.txt)")
    if not path.is_file():
        raise InputError(f"--init-from: no such file {path}")
    first = read_ground_truth(path)[0]
    if first is None:
        raise InputError(f"--init-from: the first line of {path} has no box (target absent)")
    return first


def init_boxes(texts: Sequence[str], path: Path | None, select: bool) -> list[Box]:
    """The targets' boxes from ``--init`` (repeatable) or ``--init-from``; none with
    ``--select``, whose page gives them."""
    if select:
        if texts or path is not None:
            raise InputError("--select draws the boxes in the browser: give it without --init or --init-from")
        return []
    if len(texts) > 1:
        if path is not None:
            raise InputError("give the boxes with --init (repeated) or --init-from, not both")
        return [init_box(text, None) for text in texts]
    return [init_box(texts[0] if texts else None, path)]


def run(console: Console, frames: Iterator[Any], tracker: Stepper[Any], sinks: list[Sink[Any]], stats: RunStats,
        summary: Any, stopper: GracefulStop, src: Any, sampler: Any,
        watch: Callable[[Any, Any], None] | None = None,
        answered: list[tuple[int, Box, float]] | None = None) -> None:
    """Track ``frames`` with a progress bar until they end or ``stopper`` stops the run;
    ``summary.add`` gets every frame's record (a :class:`FrameRecord`, or several
    targets' :class:`FrameTargets`); ``watch``, when given, gets every frame's image and
    record; ``answered``, when given (one target), gets every frame's ``(index, box,
    confidence)``, for scoring the run."""
    columns = [TextColumn("[progress.description]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[fps]} FPS  {task.fields[state]}"), TimeElapsedColumn()]
    with Progress(*columns, console=console, transient=False) as bar:
        task = bar.add_task("tracking", total=src.frame_count - 1 if src.frame_count else None, fps="-", state="")
        ema: list[float] = []

        def on_record(image: Any, record: Any) -> None:
            summary.add(record)
            if answered is not None:
                answered.append((record.frame, record.box, record.confidence))
            step = record.t_step_ms / 1000.0
            ema.append(step if not ema else 0.9 * ema[-1] + 0.1 * step)
            ema[:] = ema[-1:]
            if sampler is not None and ema[0] > 0:
                sampler.report_tracking_rate(1.0 / ema[0])
            if stats.frames % 5 == 0:
                bar.update(task, advance=5, fps=f"{1.0 / ema[0]:.0f}" if ema[0] > 0 else "-",
                           state=_state_text(record))
            if watch is not None:
                watch(image, record)

        if sampler is not None:
            sampler.tracking_started()
        # closed here, not when collected: its finally fills the run's wall and CPU time
        with closing(track_frames(frames, tracker, sinks, stats, stop=stopper.event, whole=stopper.deferred)) as run:
            for item, record in run:
                on_record(item.image, record)
        bar.update(task, completed=stats.frames)


def _state_text(record: FrameRecord | FrameTargets) -> str:
    if isinstance(record, FrameTargets):
        return "  ".join(f"{n}:{r.state}" for n, r in enumerate(record.records, start=1))
    return f"{record.state} Q={record.q_t:.2f}"


def limited(frames: Iterator[Any], n: int | None) -> Iterator[Any]:
    for i, item in enumerate(frames):
        if n is not None and i >= n:
            return
        yield item
