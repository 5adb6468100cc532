"""Load JSON as the strictest readers do (``JSON.parse``, ``jq``): ``NaN`` and
``Infinity`` are errors, not numbers."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def _refuse(constant: str) -> Any:
    raise ValueError(f"{constant} is not JSON")


def load_strict(path: Path) -> Any:
    """The JSON document at ``path``; ValueError on anything a strict parser refuses."""
    return json.loads(path.read_text(encoding="utf-8"), parse_constant=_refuse)
