"""Every JSON file hclt writes goes through here: strict JSON, written atomically.

Python's ``json`` writes ``NaN`` and ``Infinity`` by default, which ``JSON.parse``, ``jq``
and most parsers refuse; a report with "no LOST frame" in it must still load. Non-finite
numbers are written as ``null`` (the absence of a value, which is what they mean here).
The file is written beside its name and renamed (:mod:`hclt_cli.io.atomic`), so a reader
never sees half a report and an interrupted or failed write leaves the previous file (or
none), never an empty one.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from hclt_cli.errors import OutputError
from hclt_cli.io.atomic import write_text_atomic


def strict(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (dicts, lists, tuples)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict(v) for v in value]
    return value


def dumps(value: Any, **kwargs: Any) -> str:
    """Strict JSON text of ``value`` (see :func:`strict`)."""
    return json.dumps(strict(value), allow_nan=False, **kwargs)


def write_json(path: Path, data: Any, *, sort_keys: bool = False) -> None:
    """Write ``data`` as indented strict JSON at ``path``, atomically; an
    :class:`OutputError` line when the disk refuses."""
    text = dumps(data, indent=2, sort_keys=sort_keys) + "\n"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, text, sync=True)
    except OSError as err:
        raise OutputError(f"cannot write {path}: {err.strerror or err}") from None
