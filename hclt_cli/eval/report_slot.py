"""Where an evaluation's report and plots go, so that no evaluation overwrites another's.

A dataset's results folder is shared by every evaluation made into it. Their
per-sequence results are kept per tracker and reused, but a report and its plots say
what one evaluation selected: its trackers, its sequences, the device profile, the
parameters. Scoring a few sequences again (the long-term ones, say) or another set of
trackers must not replace the report of the whole run without a word. So a report
records its selection, an evaluation rewrites the report of its own selection, and
another selection takes the first free name: ``report-2.json``, with ``success-2.png``
and the other plots of that evaluation beside it. A report that cannot be read, or that
has no selection (written before reports recorded one), belongs to someone else and
is kept.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hclt_cli.io.json_out import dumps

STEM = "report"
_NAME = re.compile(rf"{STEM}(-[0-9]+)?\.json")


@dataclass(frozen=True)
class ReportSlot:
    """One evaluation's names in a dataset's results folder: ``report<suffix>.json`` and
    ``<plot><suffix>.png``."""

    folder: Path
    suffix: str

    @property
    def report(self) -> Path:
        return self.folder / f"{STEM}{self.suffix}.json"


def report_slot(folder: Path, selection: Mapping[str, Any]) -> ReportSlot:
    """The slot whose report holds ``selection`` (JSON-able), else the first free one.
    The caller holds the folder's lock until it has written there, so two evaluations
    cannot take one free name."""
    wanted = json.loads(dumps(selection))
    taken = set()
    for path in sorted(folder.glob(f"{STEM}*.json")):
        match = _NAME.fullmatch(path.name)
        if match is None:
            continue
        suffix = match.group(1) or ""
        if _selection_of(path) == wanted:
            return ReportSlot(folder, suffix)
        taken.add(suffix)
    n = 1
    while (suffix := "" if n == 1 else f"-{n}") in taken:
        n += 1
    return ReportSlot(folder, suffix)


def _selection_of(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8")).get("selection")
    except (OSError, ValueError, AttributeError):
        return None
