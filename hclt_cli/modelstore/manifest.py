"""The model manifest: the one table of which model files exist and what they must hash to.

The manifest is data, not code, so that adding a model or re-pinning a commit is one
reviewed edit to ``models/manifest.toml`` (see the comment at its top for the schema).
It ships in the wheel as ``hclt_cli/models_manifest.toml`` (pyproject force-includes it)
and is read from the repository in an editable install; :func:`find_manifest` knows both.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hclt_cli.errors import ModelError

SCHEMA = 1
_PLAIN_NAME = re.compile(r"[A-Za-z0-9_.-]+")
_PACKAGE_DIR = Path(__file__).resolve().parents[1]
"""The installed ``hclt_cli`` folder (this module's grandparent): read as a path, not
through the package root, which the bottom of the package does not import."""


CONVERTERS = ("ncnn",)
"""What ``convert`` may name: how hclt makes a model's files from its ``sources``."""


@dataclass(frozen=True)
class TensorSpec:
    """One graph input or output, as the detector that feeds the file must shape it (a
    dimension given as a name is dynamic)."""

    name: str
    dtype: str
    shape: tuple[int | str, ...]


@dataclass(frozen=True)
class ModelFile:
    """One file of a model; ``url`` is None when no upstream copy of these bytes exists."""

    name: str
    size: int
    sha256: str
    url: str | None
    inputs: tuple[TensorSpec, ...]
    outputs: tuple[TensorSpec, ...]
    source: str | None = None
    """For a converted model: the source files this one is made from (their common
    prefix, ``ncnn/lightfc_search.ncnn`` for ``.param`` and ``.bin``)."""

    @property
    def stem(self) -> str:
        """The key detectors ask for (``backbone``, ``head``...)."""
        return Path(self.name).stem


@dataclass(frozen=True)
class ModelEntry:
    """A model: its files plus the provenance a user needs to trust and redistribute it."""

    name: str
    tracker: str
    licence: str
    licence_url: str
    repo: str
    commit: str
    files: tuple[ModelFile, ...]
    source_note: str | None = None
    sources: tuple[ModelFile, ...] = ()
    """Upstream files that hclt converts into ``files`` (``convert`` says how)."""
    convert: str | None = None

    @property
    def downloadable(self) -> bool:
        """Every file can be fetched, or made from sources that can be fetched."""
        if self.convert is not None:
            return all(s.url for s in self.sources)
        return all(f.url for f in self.files)


@dataclass(frozen=True)
class Manifest:
    models: dict[str, ModelEntry]
    path: Path

    def get(self, name: str) -> ModelEntry:
        """The entry for ``name``; an unknown name is a user error that lists the known ones."""
        try:
            return self.models[name]
        except KeyError:
            raise ModelError(f"unknown model {name!r}; known: {', '.join(self.models)}") from None


def find_manifest(package_dir: Path = _PACKAGE_DIR) -> Path:
    """The manifest of this installation: the packaged copy first (a wheel), then the
    repository's (an editable install, where ``package_dir`` sits in the checkout)."""
    candidates = (
        package_dir / "models_manifest.toml",
        package_dir.parent / "models" / "manifest.toml",
    )
    for path in candidates:
        if path.is_file():
            return path
    raise ModelError(f"no model manifest found (looked for {' and '.join(map(str, candidates))})")


def load_manifest(path: Path | None = None) -> Manifest:
    """Parse and check a manifest; a malformed one is reported with the offending key."""
    path = path or find_manifest()
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise ModelError(f"cannot read model manifest {path}: {err}") from None
    except UnicodeDecodeError:
        raise ModelError(f"cannot read model manifest {path}: not UTF-8 text (a TOML file is)") from None
    if data.get("schema") != SCHEMA:
        raise ModelError(
            f"model manifest {path} has schema {data.get('schema')!r}; this hclt reads {SCHEMA}"
        )
    models: dict[str, ModelEntry] = {}
    for name, raw in data.get("models", {}).items():
        try:
            models[name] = _entry(name, raw)
        except (KeyError, TypeError, ValueError) as err:
            raise ModelError(f"model manifest {path}: models.{name}: {_describe(err)}") from None
    return Manifest(models, path)


def _entry(name: str, raw: dict[str, Any]) -> ModelEntry:
    if not _PLAIN_NAME.fullmatch(name) or name.startswith("."):
        raise ValueError("a model name is a folder name: letters, digits, '_', '-', '.', not starting with '.'")
    files = tuple(_file(i, f) for i, f in enumerate(raw["files"]))
    if not files:
        raise ValueError("no files")
    if len({f.stem for f in files}) != len(files):
        raise ValueError("two files share a stem, which is the key detectors ask for")
    convert = raw.get("convert")
    sources = tuple(_file(i, f, "sources", nested=True) for i, f in enumerate(raw.get("sources", [])))
    if convert is not None:
        if convert not in CONVERTERS:
            raise ValueError(f"convert must be one of {', '.join(CONVERTERS)}")
        names = {s.name for s in sources}
        for f in files:
            if f.source is None or not {f"{f.source}.param", f"{f.source}.bin"} <= names:
                raise ValueError(f"{f.name}: a converted file needs a 'source' whose .param and .bin are sources")
    elif sources:
        raise ValueError("sources without convert")
    return ModelEntry(
        name=name,
        tracker=_str(raw, "tracker"),
        licence=_str(raw, "licence"),
        licence_url=_str(raw, "licence_url"),
        repo=_str(raw, "repo"),
        commit=_str(raw, "commit"),
        files=files,
        source_note=raw.get("source_note"),
        sources=sources,
        convert=convert,
    )


def _file(index: int, raw: dict[str, Any], table: str = "files", nested: bool = False) -> ModelFile:
    """One file row; ``nested`` allows one sub-folder level (``ncnn/x.param``) for sources."""
    where = f"{table}[{index}]"
    sha = _str(raw, "sha256").lower()
    if len(sha) != 64 or set(sha) - set("0123456789abcdef"):
        raise ValueError(f"{where}.sha256 is not a sha256 hex digest")
    name = _str(raw, "name")
    parts = name.split("/")
    if len(parts) > (2 if nested else 1) or any(not _PLAIN_NAME.fullmatch(p) or p.startswith(".") for p in parts):
        raise ValueError(f"{where}.name must be a plain file name")
    size = raw["size"]
    if not isinstance(size, int) or size <= 0:
        raise ValueError(f"{where}.size must be a positive integer")
    return ModelFile(
        name=name,
        size=size,
        sha256=sha,
        url=raw.get("url"),
        inputs=tuple(_tensor(t) for t in raw.get("inputs", [])),
        outputs=tuple(_tensor(t) for t in raw.get("outputs", [])),
        source=raw.get("source"),
    )


def _tensor(raw: dict[str, Any]) -> TensorSpec:
    shape = tuple(d if isinstance(d, str) else int(d) for d in raw["shape"])
    return TensorSpec(_str(raw, "name"), _str(raw, "dtype"), shape)


def _str(raw: dict[str, Any], key: str) -> str:
    value = raw[key]
    if not isinstance(value, str) or not value:
        raise ValueError(f"{key!r} must be a non-empty string")
    return value


def _describe(err: Exception) -> str:
    return f"missing key {err.args[0]!r}" if isinstance(err, KeyError) else str(err)
