"""An output may never be an input, and two outputs never one file.

A run that opens its own source video for writing truncates it while it is still being
read, and two outputs given one name leave only the last one written: both lose a
user's data without a word. So every command that writes files names its inputs and
outputs here first, and is refused with one line before anything is opened for writing.

"The same file" is decided as the operating system sees it, not by spelling: an output
that exists is compared with the inputs by device and inode (so a symlink, a hard link,
``..`` or another spelling of the same path is caught), and two outputs, which need not
exist yet, by their resolved paths as well.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from hclt_cli.errors import InputError

Named = tuple[str, Path]
"""``(what it is, path)``: what the message calls the file (``the source video``,
``--mcap``) and where it is."""


def refuse_collisions(inputs: Iterable[Named], outputs: Iterable[Named], removed: Iterable[Named] = ()) -> None:
    """An :class:`InputError` if an output (or a file the run removes, ``removed``) is one
    of the ``inputs``, or if two ``outputs`` are one file."""
    read: dict[tuple[int, int], Named] = {}
    for what, path in inputs:
        identity = _identity(path)
        if identity is not None:
            read.setdefault(identity, (what, path))
    written: list[tuple[str, Path, Path, tuple[int, int] | None]] = []
    for what, path in outputs:
        identity = _identity(path)
        if identity in read:
            source, source_path = read[identity]
            raise InputError(f"{what} {path} is {source} {source_path}: an output may never overwrite an input")
        resolved = _resolved(path)
        for other, other_path, other_resolved, other_identity in written:
            if resolved == other_resolved or (identity is not None and identity == other_identity):
                raise InputError(f"{what} {path} and {other} {other_path} are one file: give them different names")
        written.append((what, path, resolved, identity))
    for what, path in removed:
        identity = _identity(path)
        if identity in read:
            source, source_path = read[identity]
            raise InputError(f"{path} would be removed ({what}), but it is {source} {source_path}")


def same_file(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` name one file (or, where neither exists, one path)."""
    identity = _identity(a)
    return _resolved(a) == _resolved(b) or (identity is not None and identity == _identity(b))


def _identity(path: Path) -> tuple[int, int] | None:
    """``(device, inode)`` of an existing file (following symlinks), else None."""
    try:
        info = os.stat(path)
    except (OSError, ValueError):
        return None
    return info.st_dev, info.st_ino


def _resolved(path: Path) -> Path:
    try:
        return path.expanduser().resolve()
    except (OSError, RuntimeError):  # a symlink loop: compare it as spelled
        return path.absolute()
