"""Where model files live, and the promise that :meth:`ModelStore.files` hands out only
files that match the manifest.

Two roots are searched, each with one folder per model, named as in the manifest:

1. the *model directory* given by ``--model-dir`` or ``HCLT_MODEL_DIR``: a shared or
   read-only copy the user points at on purpose, so it must exist;
2. the *user cache* that ``hclt models pull`` fills: ``$HCLT_CACHE_DIR``, else
   ``$XDG_CACHE_HOME/hclt/models``, else ``~/.cache/hclt/models``.

A model is taken from the first root whose folder holds any of its files, and only from
there: mixing files of one model from two places would hide a half-broken copy. The store
never prints; every problem is a :class:`~hclt_cli.errors.ModelError` whose one line says
what is wrong and the command that fixes it.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from hclt_cli.errors import ModelCorruptError, ModelError, ModelMissingError
from hclt_cli.modelstore.manifest import Manifest, ModelEntry, load_manifest
from hclt_cli.modelstore.verify import FileCheck, check_file

MODEL_DIR_ENV = "HCLT_MODEL_DIR"
CACHE_DIR_ENV = "HCLT_CACHE_DIR"
MANIFEST_ENV = "HCLT_MANIFEST"
"""A manifest to use instead of the installed one: for tests and for trying a new model."""

RootKind = Literal["model-dir", "cache"]
ModelState = Literal["verified", "missing", "corrupt", "not downloadable"]


class NotDownloadableError(ModelMissingError):
    """A model with no upstream copy is absent; only the user can place its files."""


def default_cache_dir(env: Mapping[str, str] = os.environ) -> Path:
    """The user cache root, following the XDG base-directory convention."""
    if explicit := env.get(CACHE_DIR_ENV):
        return Path(explicit).expanduser()
    xdg = env.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "hclt" / "models"


@dataclass(frozen=True)
class Location:
    kind: RootKind
    folder: Path


def _holds_other_files(folder: Path) -> bool:
    """Whether a model's folder exists with files in it that are not a download under way
    (``.part`` files): another conversion's, or a copy under other names."""
    try:
        return folder.is_dir() and any(not p.name.endswith(".part") for p in folder.iterdir())
    except OSError:  # unreadable: the message names the folder all the same
        return False


@dataclass(frozen=True)
class ModelStatus:
    """One model as found on disk: where (if anywhere) and the verdict on each file."""

    entry: ModelEntry
    location: Location | None
    checks: tuple[FileCheck, ...]
    searched: tuple[Path, ...]

    @property
    def state(self) -> ModelState:
        if self.location is None:
            return "missing" if self.entry.downloadable else "not downloadable"
        return "verified" if all(c.ok for c in self.checks) else "corrupt"

    @property
    def problems(self) -> list[str]:
        """``"head.onnx truncated (...)"`` for every file that fails its check."""
        return [f"{c.spec.name} {c.problem}" for c in self.checks if not c.ok]

    def error(self) -> ModelError | None:
        """The error :meth:`ModelStore.files` raises for this status, or None if usable."""
        if self.location is None:
            return self.missing_error()
        bad = [c for c in self.checks if not c.ok]
        if not bad:
            return None
        more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
        return ModelCorruptError(
            f"model {self.entry.name} is corrupt: {bad[0].path} {bad[0].problem}{more}; "
            f"{self._remedy()}"
        )

    def missing_error(self) -> ModelMissingError:
        """Why the model was not found, naming the command (or the action) that fixes it."""
        name = self.entry.name
        if not self.entry.downloadable:
            return NotDownloadableError(
                f"model {name} is not installed; {placement_hint(self.entry)}"
            )
        looked = ", ".join(str(p) for p in self.searched)
        others = [p for p in self.searched if _holds_other_files(p)]
        wanted = ", ".join(f.name for f in self.entry.files)
        held = (f"; {others[0]} holds other files, not {name}'s ({wanted})" if others else "")
        return ModelMissingError(
            f"model {name} is not installed (looked in {looked}{held}); "
            f"fetch it with `hclt models pull {name}`"
        )

    def _remedy(self) -> str:
        assert self.location is not None
        name, folder = self.entry.name, self.location.folder
        if not self.entry.downloadable:
            return f"replace the file in {folder} with a good copy"
        if self.location.kind == "cache":
            return f"re-download with `hclt models pull {name} --force`"
        return (
            f"replace the file in {folder}, or remove that folder and run `hclt models pull {name}`"
        )


def placement_hint(entry: ModelEntry) -> str:
    """What to do about a model hclt cannot download: the user must bring its files."""
    files = " and ".join(f.name for f in entry.files)
    return (
        "it cannot be downloaded (there is no upstream copy of its files; "
        "`hclt models list` says where they come from); "
        f"place {files} in DIR/{entry.name}/ and pass --model-dir DIR (or set {MODEL_DIR_ENV}=DIR)"
    )


class ModelStore:
    """Finds and verifies model files; the single way the rest of hclt gets a weight path."""

    def __init__(
        self,
        model_dir: Path | None = None,
        cache_dir: Path | None = None,
        manifest: Manifest | None = None,
    ) -> None:
        if model_dir is not None:
            model_dir = Path(model_dir).expanduser()
            if not model_dir.is_dir():
                what = "is not a directory" if model_dir.exists() else "does not exist"
                raise ModelError(
                    f"model directory {model_dir} (--model-dir / {MODEL_DIR_ENV}) {what}"
                )
        self.model_dir = model_dir
        self.cache_dir = (
            Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
        )
        self.manifest = manifest if manifest is not None else load_manifest()

    @classmethod
    def from_env(cls, model_dir: Path | None = None) -> ModelStore:
        """The store a command should use: ``model_dir`` (e.g. ``--model-dir``) or
        ``HCLT_MODEL_DIR``, the default cache, and ``HCLT_MANIFEST`` if set."""
        if model_dir is None and (env_dir := os.environ.get(MODEL_DIR_ENV)):
            model_dir = Path(env_dir)
        manifest_path = os.environ.get(MANIFEST_ENV)
        manifest = load_manifest(Path(manifest_path)) if manifest_path else None
        return cls(model_dir=model_dir, manifest=manifest)

    @property
    def names(self) -> list[str]:
        return list(self.manifest.models)

    def roots(self) -> list[tuple[RootKind, Path]]:
        """The roots in search order."""
        override: list[tuple[RootKind, Path]] = (
            [("model-dir", self.model_dir)] if self.model_dir else []
        )
        return [*override, ("cache", self.cache_dir)]

    def cache_folder(self, name: str) -> Path:
        """Where ``hclt models pull`` puts ``name``."""
        return self.cache_dir / self.manifest.get(name).name

    def locate(self, name: str) -> Location | None:
        """The first root holding any file of ``name``; nothing is hashed."""
        entry = self.manifest.get(name)
        for kind, root in self.roots():
            folder = root / entry.name
            if any((folder / f.name).is_file() for f in entry.files):
                return Location(kind, folder)
        return None

    def status(self, name: str) -> ModelStatus:
        """Locate ``name`` and check every file (size, then a cached sha256)."""
        entry = self.manifest.get(name)
        searched = tuple(root / entry.name for _, root in self.roots())
        location = self.locate(name)
        if location is None:
            return ModelStatus(entry, None, (), searched)
        checks = tuple(check_file(location.folder / f.name, f) for f in entry.files)
        return ModelStatus(entry, location, checks, searched)

    def folder(self, name: str) -> Path:
        """The folder ``name`` is read from, without verifying it."""
        location = self.locate(name)
        if location is None:
            raise self.status(name).missing_error()
        return location.folder

    def files(self, name: str) -> dict[str, Path]:
        """``{file stem: path}`` for ``name``, every file verified against the manifest."""
        status = self.status(name)
        if (error := status.error()) is not None:
            raise error
        return {c.spec.stem: c.path for c in status.checks}
