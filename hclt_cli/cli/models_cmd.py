"""``hclt models``: list, verify, pull and locate model weights, and convert them for the
RK3588 NPU.

Only wiring and presentation live here; finding, checking and fetching files is
:mod:`hclt_cli.modelstore`, converting is :mod:`hclt_cli.export`; neither prints. Tables
and results go to stdout, the download progress bar to stderr, and a failure ends as one
raised ``HcltError`` line.
"""

from __future__ import annotations

import math
import tempfile
import urllib.parse
from pathlib import Path

import click
from rich.console import Console
from rich.progress import (
    BarColumn,
    DownloadColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeRemainingColumn,
    TransferSpeedColumn,
)
from rich.table import Table
from rich.text import Text

from hclt_cli.cli.options import model_dir_option
from hclt_cli.errors import HcltError, InputError, ModelCorruptError, ModelError, ModelMissingError
from hclt_cli.export.compare import MIN_COSINE
from hclt_cli.export.convert import (
    QUANT_ALGORITHMS,
    ExportOptions,
    PartExport,
    export_parts,
    npu_status,
    parts_of,
)
from hclt_cli.export.toolkit import ExportError, start_toolkit
from hclt_cli.modelstore.download import DownloadPolicy
from hclt_cli.modelstore.pull import MIRROR_ENV, PullOutcome, pull_model
from hclt_cli.modelstore.store import ModelStatus, ModelStore, NotDownloadableError

_STATE_STYLE = {
    "verified": "green",
    "missing": "yellow",
    "corrupt": "bold red",
    "not downloadable": "cyan",
}

SINGLE_LAYER_EXACT = 0.99999
"""The toolkit's analysis prints cosines to five decimals: a layer at this or above
loses nothing it can show."""

_ENV_HELP = """\b
Environment:
  HCLT_MODEL_DIR     a model directory searched before the cache (= --model-dir)
  HCLT_CACHE_DIR     where `pull` puts models; default $XDG_CACHE_HOME/hclt/models,
                     else ~/.cache/hclt/models
  HCLT_MODEL_MIRROR  base URL used instead of upstream: each file is fetched from
                     <mirror>/<model>/<file name> (= pull --mirror)
  HCLT_MANIFEST      a manifest TOML used instead of the installed one (tests, new models)
"""


@click.group(epilog=_ENV_HELP)
def models() -> None:
    """List, fetch and verify model weights.

    Models are read from --model-dir (if given) and then from the user cache that
    `hclt models pull` fills; every file is checked against the manifest's size and
    sha256 before use.
    """


@models.command("list")
@model_dir_option
def list_(model_dir: Path | None) -> None:
    """Show every known model: licence, files, where found, and whether it verifies."""
    store = ModelStore.from_env(model_dir)
    statuses = [store.status(name) for name in store.names]
    table = Table(caption=_roots_caption(store), caption_justify="left")
    for column in ("name", "tracker", "licence", "files", "where found", "status", "rk3588"):
        table.add_column(column, overflow="fold")
    for status in statuses:
        entry = status.entry
        table.add_row(
            Text(entry.name, style="bold"),
            Text(entry.tracker),
            Text(entry.licence),
            Text("\n".join(f.name for f in entry.files)),
            _where(status),
            _state(status),
            _npu(status),
        )
    Console(highlight=False).print(table)
    for status in statuses:
        if status.state == "not downloadable" and status.entry.source_note:
            click.echo(f"{status.entry.name}: {status.entry.source_note}")
    for status in statuses:
        if npu_status(status.entry.name) != "converts":
            click.echo(f"{status.entry.name} on the RK3588: {npu_status(status.entry.name)}")


@models.command()
@click.argument("names", nargs=-1)
@model_dir_option
def verify(names: tuple[str, ...], model_dir: Path | None) -> None:
    """Check size and sha256 of every file of NAMES (default: all models).

    Fails if any model is corrupt, or if a model named on the command line is missing;
    without NAMES, absent models are only reported.
    """
    store = ModelStore.from_env(model_dir)
    statuses = [store.status(name) for name in _known(store, names)]
    table = Table()
    for column in ("name", "where found", "status"):
        table.add_column(column, overflow="fold")
    for status in statuses:
        table.add_row(Text(status.entry.name, style="bold"), _where(status), _state(status))
    Console(highlight=False).print(table)
    required = set(names)
    failed = [
        s
        for s in statuses
        if s.state == "corrupt" or (s.state != "verified" and s.entry.name in required)
    ]
    if len(failed) == 1:
        error = failed[0].error()
        assert error is not None
        raise error
    if failed:
        kind = ModelCorruptError if any(s.state == "corrupt" for s in failed) else ModelMissingError
        summary = ", ".join(f"{s.entry.name} ({s.state})" for s in failed)
        raise kind(f"{len(failed)} of {len(statuses)} models failed verification: {summary}")


def _mirror_url(value: str | None) -> str | None:
    """``--mirror`` (or ``HCLT_MODEL_MIRROR``) checked: a URL the downloader can fetch."""
    if value is None or value == "":
        return None
    scheme = urllib.parse.urlsplit(value).scheme.lower()
    if scheme not in ("http", "https", "file"):
        raise InputError(f"mirror {value!r} is not an http://, https:// or file:// URL")
    return value


def _finite_seconds(value: float) -> float:
    if not math.isfinite(value):
        raise InputError(f"--timeout {value} is not a number of seconds")
    return value


@models.command()
@click.argument("names", nargs=-1)
@click.option("--all", "all_", is_flag=True, help="Pull every downloadable model.")
@click.option("--force", is_flag=True, help="Download again even if a verified copy is present.")
@click.option(
    "--mirror",
    envvar=MIRROR_ENV,
    show_envvar=True,
    metavar="URL",
    callback=lambda _ctx, _param, value: _mirror_url(value),
    help="Fetch <URL>/<model>/<file name> instead of the upstream URLs.",
)
@click.option(
    "--timeout",
    type=click.FloatRange(min=0, min_open=True),
    callback=lambda _ctx, _param, value: _finite_seconds(value),
    default=30.0,
    show_default=True,
    help="Seconds one connect or read may block.",
)
@click.option(
    "--retries",
    type=click.IntRange(min=0),
    default=2,
    show_default=True,
    help="Further attempts per file after a failure that made no progress.",
)
@model_dir_option
def pull(
    names: tuple[str, ...],
    all_: bool,
    force: bool,
    mirror: str | None,
    timeout: float,
    retries: int,
    model_dir: Path | None,
) -> None:
    """Download NAMES (or --all) into the user cache, resuming interrupted downloads and
    verifying every file before it is moved into place."""
    if bool(names) == all_:
        raise InputError("give model names or --all (not both)")
    store = ModelStore.from_env(model_dir)
    targets = store.names if all_ else _known(store, names)
    policy = DownloadPolicy(timeout_s=timeout, attempts=retries + 1)
    failures: dict[str, HcltError] = {}
    with _progress_bar() as bar:
        report = _ProgressReport(bar)
        for name in targets:
            try:
                outcomes = pull_model(
                    store, name, force=force, mirror=mirror, policy=policy, progress=report
                )
            except NotDownloadableError as err:
                if all_:
                    click.echo(
                        f"{name}: skipped (not downloadable; place its files in a --model-dir)"
                    )
                else:
                    failures[name] = err
                continue
            except ModelError as err:
                failures[name] = err
                continue
            _print_outcomes(name, outcomes)
            _warn_if_shadowed(store, name)
    if len(failures) == 1:
        raise next(iter(failures.values()))
    if failures:
        raise ModelError(
            f"{len(failures)} models failed to pull: "
            + "; ".join(f"{name}: {err}" for name, err in failures.items())
        )


@models.command()
@click.argument("name")
@model_dir_option
def path(name: str, model_dir: Path | None) -> None:
    """Print the folder NAME is read from (without verifying it)."""
    click.echo(ModelStore.from_env(model_dir).folder(name))


@models.command("export-rknn")
@click.argument("name")
@click.option(
    "--int8",
    is_flag=True,
    help="Quantise the search backbone to int8 (template backbone and head stay fp16); "
    "needs --calibration.",
)
@click.option(
    "--calibration",
    type=click.Path(path_type=Path),
    metavar="DIR",
    help="A folder of your own frames (jpg/png, searched recursively): int8 calibration "
    "crops, and the sample crops of the check.",
)
@click.option(
    "--quant-algorithm",
    type=click.Choice(QUANT_ALGORITHMS),
    default="mmse",
    show_default=True,
    help="rknn-toolkit2's int8 quantiser; mmse is slower to build and more accurate.",
)
@click.option("--no-check", is_flag=True, help="Skip the comparison with onnxruntime.")
@model_dir_option
def export_rknn(
    name: str,
    int8: bool,
    calibration: Path | None,
    quant_algorithm: str,
    no_check: bool,
    model_dir: Path | None,
) -> None:
    """Convert NAME's ONNX files to .rknn for the RK3588 NPU (needs rknn-toolkit2).

    Writes backbone_127, backbone_255 and head builds (fp16; the search backbone int8
    with --int8) to an rknn/ folder next to the ONNX files, where the rknn backend looks
    for them. When the toolkit's simulator starts, each build is run on sample crops and
    compared with onnxruntime; a build below the agreement floor fails the command.
    """
    options = ExportOptions(
        int8=int8, calibration=calibration, quant_algorithm=quant_algorithm, check=not no_check
    )
    store = ModelStore.from_env(model_dir)
    store.manifest.get(name)
    split = parts_of(name)
    parts = split(store.files(name))
    with start_toolkit() as toolkit, tempfile.TemporaryDirectory(prefix="hclt-rknn-") as workdir:
        results = export_parts(parts, toolkit.rknn_class(), options, Path(workdir), toolkit.version)
    Console(highlight=False).print(_export_table(results))
    for line in _blame_lines(results):
        click.echo(line)
    failed = [r for r in results if r.passed is False]
    if failed:
        worst = min((a for r in failed for a in r.check.agreements), key=lambda a: a.cosine_min)  # type: ignore[union-attr]
        raise ExportError(
            f"{len(failed)} of {len(results)} builds disagree with onnxruntime "
            f"({', '.join(r.path.name for r in failed)}; worst cosine {worst.cosine_min:.4f} "
            f"on {worst.output}); they were written but should not be used"
        )


def _export_table(results: list[PartExport]) -> Table:
    table = Table(caption=_check_caption(results), caption_justify="left")
    for column in (
        "role",
        "file",
        "size",
        "output",
        "worst cosine",
        "max |diff| (ref max)",
        "check",
    ):
        table.add_column(column, overflow="fold")
    for result in results:
        size = f"{result.size / 1024:.0f} kB"
        check = result.check
        if check is None or check.skipped is not None:
            note = "not run" if check is None else f"skipped: {check.skipped}"
            table.add_row(
                result.part.role, result.path.name, size, "-", "-", "-", Text(note, style="yellow")
            )
            continue
        verdict = Text("ok", style="green") if result.passed else Text("FAILED", style="bold red")
        for index, agreement in enumerate(check.agreements):
            table.add_row(
                result.part.role if index == 0 else "",
                result.path.name if index == 0 else "",
                size if index == 0 else "",
                agreement.output,
                f"{agreement.cosine_min:.6f}",
                f"{agreement.max_abs_diff:.4g} ({agreement.ref_max_abs:.4g})",
                verdict if index == 0 else Text(""),
            )
    return table


def _blame_lines(results: list[PartExport]) -> list[str]:
    """Per checked build that parts from onnxruntime, the layer the toolkit's own
    analysis blames most."""
    lines = []
    for result in results:
        blamed = result.check.blamed if result.check else None
        if blamed is None:
            continue
        if blamed.single_cosine >= SINGLE_LAYER_EXACT:
            lines.append(
                f"{result.path.name}: the toolkit's analysis (worst sample) finds no layer that loses alone "
                f"(each >= {SINGLE_LAYER_EXACT}); the error builds up to output cosine {blamed.output_cosine:.5f}"
            )
        else:
            lines.append(
                f"{result.path.name}: the toolkit's analysis (worst sample) loses most at {blamed.layer} "
                f"(that layer alone: cosine {blamed.single_cosine:.5f}; output {blamed.output_cosine:.5f})"
            )
    return lines


def _check_caption(results: list[PartExport]) -> str:
    folder = results[0].path.parent if results else "-"
    floors = ", ".join(f"{precision} ≥ {floor}" for precision, floor in MIN_COSINE.items())
    checked = next((r.check.samples for r in results if r.check and not r.check.skipped), None)
    samples = f"checked on {checked} against onnxruntime" if checked else "not checked"
    return f"written to {folder}; {samples}; cosine floor {floors}"


def _known(store: ModelStore, names: tuple[str, ...]) -> list[str]:
    """``names`` (default: all), each checked against the manifest before any work."""
    for name in names:
        store.manifest.get(name)
    return list(dict.fromkeys(names)) if names else store.names


def _roots_caption(store: ModelStore) -> str:
    model_dir = str(store.model_dir) if store.model_dir else "(none)"
    return f"model dir: {model_dir}   cache: {store.cache_dir}"


def _where(status: ModelStatus) -> Text:
    if status.location is None:
        return Text("-", style="dim")
    return Text(f"{status.location.kind}: {status.location.folder}")


def _npu(status: ModelStatus) -> Text:
    """Whether export-rknn converts the model, and which builds its folder has."""
    if npu_status(status.entry.name) != "converts":
        return Text("no (below)", style="dim")
    builds = sorted(p.name.removesuffix(".rknn") for p in (status.location.folder / "rknn").glob("*.rknn")) \
        if status.location is not None else []
    return Text("export-rknn" + "".join(f"\n{b}" for b in builds), style="green")


def _state(status: ModelStatus) -> Text:
    state = status.state
    label = f"{state}: {'; '.join(status.problems)}" if state == "corrupt" else state
    return Text(label, style=_STATE_STYLE[state])


def _print_outcomes(name: str, outcomes: list[PullOutcome]) -> None:
    verbs = {
        "downloaded": "downloaded, verified",
        "kept": "already verified",
        "in model-dir": "verified in model dir",
        "converted": "converted with hclt's ncnn converter, verified",
    }
    for outcome in outcomes:
        click.echo(f"{name}/{outcome.file.name}: {verbs[outcome.action]} ({outcome.path})")


def _warn_if_shadowed(store: ModelStore, name: str) -> None:
    """A corrupt copy in --model-dir still wins over the fresh cache copy: say so."""
    status = store.status(name)
    if (
        status.location is not None
        and status.location.kind == "model-dir"
        and status.state != "verified"
    ):
        click.echo(
            f"hclt: warning: {name} is still read from {status.location.folder}, which fails "
            f"verification; fix or remove it to use the downloaded copy",
            err=True,
        )


def _progress_bar() -> Progress:
    """Bytes, speed and time left per file, on stderr; off when stderr is not a terminal
    (a log gets the result lines, not a redrawn bar)."""
    console = Console(stderr=True)
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        DownloadColumn(),
        TransferSpeedColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=True,
        disable=not console.is_terminal,
    )


class _ProgressReport:
    """Adapts pull's ``(label, done, total)`` callback to one rich task per file."""

    def __init__(self, bar: Progress) -> None:
        self._bar = bar
        self._tasks: dict[str, TaskID] = {}

    def __call__(self, label: str, done: int, total: int) -> None:
        task = self._tasks.get(label)
        if task is None:
            self._tasks[label] = self._bar.add_task(label, total=total, completed=done)
        else:
            self._bar.update(task, completed=done)
