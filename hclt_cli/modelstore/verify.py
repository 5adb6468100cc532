"""Checking one file against its manifest row: size first (cheap), then sha256.

Digests are remembered per process, keyed by (path, size, mtime), because ``hclt eval``
builds one tracker per sequence and would otherwise re-hash the same weights every time;
any rewrite of the file changes its mtime or size and so forces a fresh hash.
"""

from __future__ import annotations

import hashlib
import os
import stat
import threading
from dataclasses import dataclass
from pathlib import Path

from hclt_cli.modelstore.manifest import ModelFile

_CHUNK = 1 << 20
_digests: dict[tuple[str, int, int], str] = {}
_lock = threading.Lock()


@dataclass(frozen=True)
class FileCheck:
    """The verdict on one file; ``problem`` is None when the file is usable."""

    spec: ModelFile
    path: Path
    problem: str | None
    """``"missing"``, ``"truncated (size X of Y bytes)"``, ``"sha256 mismatch (...)"``..."""

    @property
    def ok(self) -> bool:
        return self.problem is None


def sha256_file(path: Path) -> str:
    """Hex sha256 of ``path``, hashed at most once per (path, size, mtime) in this process."""
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    with _lock:
        cached = _digests.get(key)
    if cached is not None:
        return cached
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        while chunk := fh.read(_CHUNK):
            digest.update(chunk)
    hexdigest = digest.hexdigest()
    with _lock:
        _digests[key] = hexdigest
    return hexdigest


def check_file(path: Path, spec: ModelFile) -> FileCheck:
    """Compare ``path`` with ``spec``; a wrong size is reported without hashing."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return FileCheck(spec, path, "missing")
    except OSError as err:
        return FileCheck(spec, path, f"unreadable ({err.strerror})")
    if stat.S_ISDIR(st.st_mode):
        return FileCheck(spec, path, "is a folder, not the model file")
    size = st.st_size
    if size < spec.size:
        return FileCheck(spec, path, f"truncated (size {size} of {spec.size} bytes)")
    if size > spec.size:
        return FileCheck(spec, path, f"too large (size {size}, expected {spec.size} bytes)")
    try:
        actual = sha256_file(path)
    except OSError as err:
        return FileCheck(spec, path, f"unreadable ({err.strerror})")
    if actual != spec.sha256:
        return FileCheck(
            spec, path, f"sha256 mismatch (got {actual[:12]}..., expected {spec.sha256[:12]}...)"
        )
    return FileCheck(spec, path, None)
