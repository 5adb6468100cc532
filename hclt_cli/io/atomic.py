"""Writing a file whole or not at all: the text goes to a temporary file beside it,
which is then renamed over it, so a reader sees the old file or the new one and an
interrupted write leaves no half file under the real name.

The temporary name is unique to the writer (its process id and a random token): with a
fixed ``<name>.tmp``, two processes writing one file at once would write into one
temporary, and one of them would rename the other's half-written text into place.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Callable
from pathlib import Path

from hclt_cli.errors import OutputError


def temp_beside(path: Path) -> Path:
    """A name beside ``path`` that no other writer uses, for writing it before the rename."""
    return path.with_name(f"{path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp")


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """Have ``write`` write the file at the temporary name it is given, then rename it to
    ``path``; the temporary is removed if ``write`` fails."""
    tmp = temp_beside(path)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: Path, text: str, *, sync: bool = False) -> None:
    """Write ``text`` (UTF-8) at ``path`` through a temporary of its own; ``sync`` flushes it
    to the disk before the rename, for files that must survive a power loss."""

    def write(tmp: Path) -> None:
        with tmp.open("x", encoding="utf-8") as fh:
            fh.write(text)
            if sync:
                fh.flush()
                os.fsync(fh.fileno())

    write_atomic(path, write)


def check_can_write(path: Path, what: str) -> None:
    """An :class:`OutputError` now, before a long run, if the file ``path`` (an option's
    ``what``) could not be written at its end: it is a folder, the nearest folder above
    it that exists is a file, or that folder is not writable. Nothing is created."""
    if os.path.isdir(path):
        raise OutputError(f"{what} {path} is a folder; give a file name")
    reason = _unwritable_parent(path)
    if reason is not None:
        raise OutputError(f"{what} {path}: {reason}")


def open_error(path: Path, err: OSError) -> OutputError:
    """The one line for a file ``path`` that could not be opened for writing (``err``),
    said of the path the user gave: the operating system's "File exists" or "Not a
    directory" for a file where a folder of the path should be names that file."""
    reason = "it is a folder" if os.path.isdir(path) else _unwritable_parent(path)
    return OutputError(f"cannot write {path}: {reason or err.strerror or err}")


def _unwritable_parent(path: Path) -> str | None:
    """Why no file can be made at ``path`` for its folders: the nearest one above it that
    exists is a file, or is not writable (None: it is a writable folder). ``os.path``'s
    tests, which say False where a folder cannot be entered instead of raising."""
    parent = path.parent
    while not os.path.exists(parent) and parent != parent.parent:
        parent = parent.parent
    if not os.path.isdir(parent):
        return f"{parent} is a file, not a folder"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"{parent} is not writable"
    return None
