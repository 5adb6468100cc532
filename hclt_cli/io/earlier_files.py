"""The files a run's outputs replace, kept until the run has really started.

A run writes into a folder that may hold an earlier run's files (the same ``--out``
twice), and an explicit path such as ``--mcap`` may name a file that exists. Opening the
outputs one after the other truncates each file as it goes, so an output that then fails
to open (a folder where the MCAP log should go, a live port taken), or a tracker that
fails on the first frame, would leave the earlier run's CSV and video emptied: lost
without a word, although the run wrote nothing. So the files are first moved aside,
beside themselves under a hidden name; if the run fails before its first frame is
written they are put back as they were, and once it is written they are deleted, and
named for the caller to say what was replaced.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable
from pathlib import Path

from hclt_cli.errors import OutputError

ASIDE_SUFFIX = ".hclt-earlier"
"""Appended to a file's hidden name while it is set aside (``.track.csv.hclt-earlier``)."""


class EarlierFiles:
    """The existing files among ``paths``, moved aside (:meth:`set_aside`) until
    :meth:`restore` or :meth:`discard`."""

    def __init__(self) -> None:
        self._moved: list[tuple[Path, Path]] = []

    @classmethod
    def set_aside(cls, paths: Iterable[Path]) -> EarlierFiles:
        """Move every existing file of ``paths`` aside; a file that cannot be moved is an
        :class:`OutputError`, with the ones moved before it put back."""
        earlier = cls()
        for path in dict.fromkeys(paths):
            # A symlink stays: the run writes through it, where the user pointed it (another
            # disk, a device); only a file of its own is moved aside.
            if os.path.islink(path) or not os.path.isfile(path):
                continue
            aside = path.with_name(f".{path.name}{ASIDE_SUFFIX}")
            if os.path.lexists(aside):
                earlier.restore()
                raise OutputError(f"{aside} holds the file {path} had before a run that was cut off while "
                                  f"replacing it; move it back or away, then run again")
            try:
                os.replace(path, aside)
            except OSError as err:
                earlier.restore()
                raise OutputError(f"cannot replace {path}: {err.strerror or err}") from None
            earlier._moved.append((path, aside))
        return earlier

    @property
    def paths(self) -> list[Path]:
        """The files set aside, by their own names."""
        return [path for path, _ in self._moved]

    def restore(self) -> None:
        """Put every file back where it was (over whatever was written there since)."""
        for path, aside in reversed(self._moved):
            with contextlib.suppress(OSError):  # nothing better to do than leave it aside
                os.replace(aside, path)
        self._moved = []

    def discard(self) -> list[Path]:
        """Delete the files set aside: the new outputs replaced them. Returns their names."""
        paths = self.paths
        for _, aside in self._moved:
            with contextlib.suppress(OSError):  # left under its hidden name, which the next run names
                aside.unlink(missing_ok=True)
        self._moved = []
        return paths
