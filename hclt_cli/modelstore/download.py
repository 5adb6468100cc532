"""Fetching one model file over HTTP so that a flaky link costs only what is left.

Bytes go to ``<file>.part`` next to the destination. A later attempt (a retry, or the
next ``hclt models pull`` after Ctrl-C) asks only for the rest with a ``Range`` request;
a server that ignores it (``200``) is read from the start again, and one that refuses it
(``416``) makes us drop the ``.part`` and start over. Only a file whose size and sha256
match the manifest is moved into place, with ``os.replace`` so a reader never sees a
half-written weight file. Standard library only: the tool must install anywhere.
"""

from __future__ import annotations

import http.client
import os
import re
import ssl
import time
import urllib.error
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from hclt_cli.errors import ModelCorruptError, ModelError
from hclt_cli.modelstore.manifest import ModelFile
from hclt_cli.modelstore.verify import check_file
from hclt_cli.version import __version__

ProgressCallback = Callable[[int, int], None]
"""``(bytes on disk so far, total bytes)``, called as the download advances (and with a
smaller value when a server forces a restart)."""

_CHUNK = 64 * 1024
_RETRY_STATUS = {408, 429, 500, 502, 503, 504}
_CONTENT_RANGE = re.compile(r"bytes (\d+)-")
_TRANSIENT = (
    urllib.error.URLError,
    http.client.HTTPException,
    TimeoutError,
    ConnectionError,
    ssl.SSLError,
)


class DownloadError(ModelError):
    """The network or the server failed; the message says how, and how often we tried."""


@dataclass(frozen=True)
class DownloadPolicy:
    """How hard to try. ``timeout_s`` bounds each blocking socket operation (connect or
    one read), not the whole file; ``attempts`` counts the first try; the wait between
    attempts doubles from ``backoff_s``."""

    timeout_s: float = 30.0
    attempts: int = 3
    backoff_s: float = 1.0


DEFAULT_POLICY = DownloadPolicy()


class _ShortBody(Exception):
    """The connection ended before the file did; the ``.part`` is kept for a resume."""


class _Restart(Exception):
    """The ``.part`` cannot be resumed (416, or a range we did not ask for); it is gone."""


class _Fatal(Exception):
    """A failure retrying will not fix (e.g. 404)."""


def download(
    url: str,
    dest: Path,
    spec: ModelFile,
    *,
    policy: DownloadPolicy = DEFAULT_POLICY,
    progress: ProgressCallback | None = None,
    fresh: bool = False,
) -> None:
    """Fetch ``url`` into ``dest``, which afterwards is verified against ``spec``.

    ``fresh`` drops any ``.part`` first (``--force``: the user distrusts what is there).
    An attempt that got some bytes before failing does not count against
    ``policy.attempts``: on a link that drops every few seconds the file still arrives.
    Raises :class:`DownloadError` when the attempts ran out or the server refused, and
    :class:`~hclt_cli.errors.ModelCorruptError` when the server's bytes do not verify.
    """
    part = dest.with_name(dest.name + ".part")
    label = f"{dest.parent.name}/{dest.name}"
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
        if fresh:
            part.unlink(missing_ok=True)
        failures, wait, last_error = 0, 0.0, ""
        while failures < policy.attempts:
            time.sleep(wait)
            before = _size(part)
            try:
                resumed = _fetch(url, part, spec.size, policy.timeout_s, progress)
            except _Fatal as err:
                raise DownloadError(f"cannot download {label} from {url}: {err}") from None
            except _Restart as err:
                failures, wait, last_error = failures + 1, 0.0, str(err)
                continue
            except (_ShortBody, *_TRANSIENT) as err:
                if _size(part) <= before:
                    failures += 1
                wait = policy.backoff_s * 2 ** max(failures - 1, 0)
                last_error = _describe(err, policy.timeout_s)
                continue
            check = check_file(part, spec)
            if check.ok:
                os.replace(part, dest)
                return
            part.unlink()
            if not resumed:
                raise ModelCorruptError(
                    f"{label} from {url} failed verification: {check.problem}; "
                    "refused it and deleted the download"
                )
            failures, wait = failures + 1, 0.0
            last_error = f"the resumed {part.name} did not verify ({check.problem})"
    except OSError as err:
        raise DownloadError(f"cannot write {err.filename or part}: {err.strerror or err}") from None
    raise DownloadError(
        f"cannot download {label} from {url} after {policy.attempts} failed "
        f"attempt{'s' if policy.attempts != 1 else ''}: {last_error}"
    )


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except FileNotFoundError:
        return 0


def _fetch(
    url: str, part: Path, total: int, timeout_s: float, progress: ProgressCallback | None
) -> bool:
    """One request: append the missing bytes of ``url`` to ``part``.

    Returns whether the bytes now in ``part`` were (partly) there before this call, so
    that a verification failure can be blamed on a stale ``.part`` rather than the server.
    """
    offset = _size(part)
    if offset > total:
        part.unlink()
        offset = 0
    if offset == total:
        return True
    headers = {"User-Agent": f"hclt/{__version__}"}
    if offset:
        headers["Range"] = f"bytes={offset}-"
    try:
        response = urllib.request.urlopen(
            urllib.request.Request(url, headers=headers), timeout=timeout_s
        )
    except urllib.error.HTTPError as err:
        err.close()
        if err.code == 416 and offset:
            part.unlink()
            raise _Restart("the server refused to resume (HTTP 416)") from None
        if err.code in _RETRY_STATUS:
            raise
        raise _Fatal(f"HTTP {err.code} {err.reason}") from None
    with response:
        if response.status == 206:
            match = _CONTENT_RANGE.match(response.headers.get("Content-Range", ""))
            if not match or int(match.group(1)) != offset:
                part.unlink()
                raise _Restart("the server answered a different range than asked")
            mode = "ab"
        else:
            offset, mode = 0, "wb"
        done = _stream(response, part, mode, offset, total, progress)
    if done < total:
        raise _ShortBody(f"the connection closed after {done} of {total} bytes")
    return offset > 0


def _stream(
    response: http.client.HTTPResponse,
    part: Path,
    mode: str,
    done: int,
    total: int,
    progress: ProgressCallback | None,
) -> int:
    """Copy the body to ``part``, stopping one chunk past ``total`` so that a server that
    sends too much cannot fill the disk; verification then rejects the file."""
    with part.open(mode) as fh:
        if progress:
            progress(done, total)
        while done <= total and (chunk := response.read(_CHUNK)):
            fh.write(chunk)
            done += len(chunk)
            if progress:
                progress(done, total)
        fh.flush()
        os.fsync(fh.fileno())
    return done


def _describe(err: BaseException, timeout_s: float) -> str:
    """One short phrase for a network failure (no errno noise, no nested reprs)."""
    if isinstance(err, urllib.error.HTTPError):
        return f"HTTP {err.code} {err.reason}"
    if isinstance(err, urllib.error.URLError):
        if not isinstance(err.reason, BaseException):
            return str(err.reason)
        err = err.reason
    if isinstance(err, TimeoutError):
        return f"timed out after {timeout_s:g} s"
    if isinstance(err, OSError) and err.strerror:
        return err.strerror
    return str(err) or type(err).__name__
