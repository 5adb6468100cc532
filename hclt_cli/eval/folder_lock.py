"""One evaluation at a time in a tracker's results folder.

A tracker's folder holds one configuration (``config.json``) and the results made with
it (:mod:`hclt_cli.eval.results`). Two evaluations writing into it at once with
different configurations (``--param`` values, a profile) would leave results of one
under the configuration of the other, and a later run would trust them from the cache.
So an evaluation holds an exclusive lock on each tracker folder it uses, from before it
reads the cache until its report is written. A second evaluation waits its turn, saying
for whom, and then finds the folder as the first one left it: with its own configuration
it reuses the results, with another one it clears them and runs again.

The lock is ``flock`` on a ``.lock`` file in the folder: the kernel releases it when its
process ends, however it ends, so a killed evaluation never leaves a stale lock behind.
Folders are locked in sorted order, so two evaluations sharing several trackers cannot
wait for each other forever.
"""

from __future__ import annotations

import fcntl
import os
import socket
from collections.abc import Callable, Iterable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

from hclt_cli.errors import OutputError

LOCK_NAME = ".lock"


@contextmanager
def folders_locked(folders: Iterable[Path], on_wait: Callable[[Path, str], None]) -> Iterator[None]:
    """Hold the lock of every folder in ``folders`` (created if missing) for the block.
    ``on_wait(folder, holder)`` is called before waiting for a folder another process
    holds (``holder`` says which). A folder that cannot be created or written is an
    :class:`OutputError`, before any work."""
    with ExitStack() as stack:
        for folder in sorted({Path(os.path.abspath(f)) for f in folders}):
            fd = _open_lock(folder)
            stack.callback(os.close, fd)  # closing the file releases the lock
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                on_wait(folder, _holder(fd))
                fcntl.flock(fd, fcntl.LOCK_EX)
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"hclt eval, pid {os.getpid()} on {socket.gethostname()}\n".encode(), 0)
            stack.callback(os.ftruncate, fd, 0)  # left empty: the folder holds the same files after every run
        yield


def _open_lock(folder: Path) -> int:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        return os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as err:
        raise OutputError(f"cannot write results in {folder}: {(err.strerror or str(err)).lower()}") from None


def _holder(fd: int) -> str:
    text = os.pread(fd, 200, 0).decode(errors="replace").strip()
    return text or "another hclt eval"
