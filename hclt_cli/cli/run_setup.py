"""What ``hclt track`` and ``hclt profile`` share beyond the run itself
(:mod:`hclt_cli.runner`): the init box from the command line, the progress bar and the
note of what the outputs replaced."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from hclt_cli.errors import InputError
from hclt_cli.eval.datasets import read_ground_truth
from hclt_cli.geometry import Box, parse_box
from hclt_cli.loop.record import FrameRecord
from hclt_cli.loop.targets import FrameTargets
from hclt_cli.runner import Record, Run, Tracked


def init_box(text: str | None, path: Path | None) -> Box:
    if text is not None and path is not None:
        raise InputError("give the target box with --init or --init-from, not both")
    if text is None and path is None:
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
    if not path.exists():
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


def announce_replaced(console: Console, replaced: Sequence[Path]) -> None:
    """One line naming the files of before that the run's outputs replace or remove (an
    earlier run's in the same folder, an existing file an output was named for), so that
    none goes without a word."""
    if replaced:
        console.print(f"[yellow]note:[/] this run replaces what was there before: {', '.join(map(str, replaced))}",
                      highlight=False, soft_wrap=True)


def progress(console: Console, run: Run, records: Iterator[Tracked]) -> Iterator[Tracked]:
    """``records`` (``run``'s, after the init frame) with a progress bar: frames, the
    tracking rate the sampler is fed, each target's state."""
    columns = [TextColumn("[progress.description]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[fps]} FPS  {task.fields[state]}"), TimeElapsedColumn()]
    assert run.source is not None
    count = run.source.frame_count
    with Progress(*columns, console=console, transient=False) as bar:
        task = bar.add_task("tracking", total=count - 1 if count else None, fps="-", state="")
        for image, record in records:
            if run.stats.frames % 5 == 0:
                fps = run.feedback.fps
                bar.update(task, advance=5, fps=f"{fps:.0f}" if fps else "-", state=_state_text(record))
            yield image, record
        bar.update(task, completed=run.stats.frames)


def _state_text(record: Record) -> str:
    if isinstance(record, FrameTargets):
        return "  ".join(f"{n}:{r.state}" for n, r in enumerate(record.records, start=1))
    if isinstance(record, FrameRecord):
        return f"{record.state} Q={record.q_t:.2f}"
    return ""
