"""``hclt models pull`` without the terminal: decide which files of a model need fetching,
fetch them into the user cache, and say what was done.

Files already in the cache and verified are kept (``force`` re-fetches them), and a model
already verified in the ``--model-dir`` is left alone, since the store would read that
copy anyway. A model whose files hclt makes itself (``convert`` in the manifest) has its
sources fetched — or taken from the ``--model-dir``, where they are verified in place —
and converted into the cache; the converted files must match the manifest's sha256, and
are moved into place only when every one of them does, so a failed pull leaves nothing
half-written. A mirror (``HCLT_MODEL_MIRROR``, or ``--mirror``) replaces every upstream
URL by ``<mirror>/<model>/<file name>``: the layout of a model folder, so serving
such a folder over HTTP is a working mirror.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Literal

from hclt_cli.errors import ModelCorruptError, first_line
from hclt_cli.modelstore.download import DEFAULT_POLICY, DownloadError, DownloadPolicy, download
from hclt_cli.modelstore.manifest import ModelEntry, ModelFile
from hclt_cli.modelstore.store import ModelStore, NotDownloadableError, placement_hint
from hclt_cli.modelstore.verify import check_file

MIRROR_ENV = "HCLT_MODEL_MIRROR"

PullProgress = Callable[[str, int, int], None]
"""``(label "model/file", bytes done, total bytes)``; see :data:`download.ProgressCallback`."""

PullAction = Literal["downloaded", "kept", "in model-dir", "converted"]


@dataclass(frozen=True)
class PullOutcome:
    file: ModelFile
    path: Path
    action: PullAction


def file_url(entry: ModelEntry, spec: ModelFile, mirror: str | None) -> str | None:
    """Where to fetch ``spec`` from: the mirror if one is set, else the pinned upstream URL."""
    if mirror:
        return f"{mirror.rstrip('/')}/{entry.name}/{spec.name}"
    return spec.url


def pull_model(
    store: ModelStore,
    name: str,
    *,
    force: bool = False,
    mirror: str | None = None,
    policy: DownloadPolicy = DEFAULT_POLICY,
    progress: PullProgress | None = None,
) -> list[PullOutcome]:
    """Make ``name`` present and verified in the user cache (or confirm it is in the
    model directory). Raises :class:`NotDownloadableError` for a model that has no
    upstream copy and is not present, and the errors of :func:`download.download`."""
    entry = store.manifest.get(name)
    status = store.status(name)
    if not force and status.state == "verified":
        assert status.location is not None
        action: PullAction = "in model-dir" if status.location.kind == "model-dir" else "kept"
        return [PullOutcome(c.spec, c.path, action) for c in status.checks]
    if not entry.downloadable:
        raise NotDownloadableError(f"model {name}: {placement_hint(entry)}")
    folder = store.cache_folder(name)
    if entry.convert is not None:
        return _pull_converted(store, entry, folder, force, mirror, policy, progress)
    return [_fetch(entry, spec, folder, force, mirror, policy, progress) for spec in entry.files]


def _fetch(entry: ModelEntry, spec: ModelFile, folder: Path, force: bool, mirror: str | None,
           policy: DownloadPolicy, progress: PullProgress | None) -> PullOutcome:
    """One file into ``folder``: kept when already verified there, else downloaded."""
    dest = folder / spec.name
    if not force and check_file(dest, spec).ok:
        return PullOutcome(spec, dest, "kept")
    url = file_url(entry, spec, mirror)
    assert url is not None, "a downloadable model has a URL for every file it fetches"
    label = f"{entry.name}/{spec.name}"
    download(url, dest, spec, policy=policy, progress=partial(progress, label) if progress else None,
             fresh=force)
    return PullOutcome(spec, dest, "downloaded")


def _pull_converted(store: ModelStore, entry: ModelEntry, folder: Path, force: bool, mirror: str | None,
                    policy: DownloadPolicy, progress: PullProgress | None) -> list[PullOutcome]:
    """Sources from the model directory (when verified there) or fetched into the cache,
    then every file converted in a scratch folder, checked, and moved into place."""
    from hclt_cli.export.ncnn import TensorIO, convert_files

    sources: dict[str, Path] = {}
    outcomes = []
    for spec in entry.sources:
        local = store.model_dir / entry.name / spec.name if store.model_dir else None
        check = check_file(local, spec) if local is not None and local.exists() else None
        if local is not None and check is not None and check.ok:
            sources[spec.name] = local
            outcomes.append(PullOutcome(spec, local, "in model-dir"))
            continue
        try:
            outcome = _fetch(entry, spec, folder, force, mirror, policy, progress)
        except DownloadError as err:
            if local is None or check is None:
                raise
            # the copy the user pointed at is what is wrong; that the fetch failed too is second
            raise ModelCorruptError(f"model {entry.name}: {local} fails its check ({check.problem}), and "
                                    f"fetching a good copy failed: {first_line(err)}") from None
        sources[spec.name] = outcome.path
        outcomes.append(outcome)
    folder.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=".converting-", dir=folder))
    try:
        for spec in entry.files:
            assert spec.source is not None, "the manifest checks that converted files name their source"
            made = scratch / spec.name
            convert_files(sources[f"{spec.source}.param"], sources[f"{spec.source}.bin"], made,
                          [TensorIO(t.name, t.shape) for t in spec.inputs],
                          [TensorIO(t.name, t.shape) for t in spec.outputs])
            check = check_file(made, spec)
            if not check.ok:
                raise ModelCorruptError(f"model {entry.name}: the converted {spec.name} does not match the "
                                        f"manifest ({check.problem}); its sources verified, so this hclt's "
                                        "converter and the manifest disagree")
        for spec in entry.files:
            (scratch / spec.name).replace(folder / spec.name)
            outcomes.append(PullOutcome(spec, folder / spec.name, "converted"))
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return outcomes
