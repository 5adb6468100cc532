"""The per-frame CSV log: one row per processed frame, columns from :class:`FrameRecord`.

Rows are flushed as they are written, so a run that is killed still leaves every row it
processed on disk, readable by any CSV reader.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import IO

from hclt_cli.errors import OutputError
from hclt_cli.io.atomic import open_error
from hclt_cli.loop.record import COLUMNS, FrameRecord
from hclt_cli.loop.targets import FrameTargets


class CsvRecordWriter:
    """Append :class:`FrameRecord` rows to a CSV file with a header; also a pipeline
    sink (``write(frame, record)``). ``columns``: the record fields to write, in order
    (default: all of them)."""

    name = "csv"
    frame_use = "none"
    """It never needs the image (a threaded CSV sink holds no frames)."""

    def __init__(self, path: Path, columns: Sequence[str] = COLUMNS) -> None:
        self.path = path
        self.columns = tuple(columns)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file: IO[str] | None = path.open("w", newline="")
        except OSError as err:
            raise open_error(path, err) from None
        self._writer = csv.writer(self._file)
        self._writer.writerow(self.columns)
        self.rows = 0

    def write(self, frame: object, record: FrameRecord) -> None:
        self.log(record)

    def write_record(self, record: FrameRecord) -> None:
        self.log(record)

    def log(self, record: FrameRecord | _Numbered) -> None:
        assert self._file is not None, "writer is closed"
        try:
            self._writer.writerow([_cell(getattr(record, c)) for c in self.columns])
            self._file.flush()
        except OSError as err:
            raise OutputError(f"cannot write {self.path}: {err.strerror or err}") from None
        self.rows += 1

    def close(self) -> None:
        if self._file is not None:
            file, self._file = self._file, None
            try:
                file.close()
            except OSError as err:
                raise OutputError(f"cannot write {self.path}: {err.strerror or err}") from None

    def __enter__(self) -> CsvRecordWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class TargetsCsvWriter:
    """The CSV of a run with several targets: the columns of :class:`CsvRecordWriter`
    after a ``target`` column (1, 2, ...), one row per target per frame, in target order;
    also a pipeline sink of :class:`~hclt_cli.loop.targets.FrameTargets`."""

    name = "csv"
    frame_use = "none"

    def __init__(self, path: Path) -> None:
        self._rows = CsvRecordWriter(path, ("target", *COLUMNS))
        self.path = path

    def write(self, frame: object, targets: FrameTargets) -> None:
        self.write_record(targets)

    def write_record(self, targets: FrameTargets) -> None:
        for target, record in enumerate(targets.records, start=1):
            self._rows.log(_Numbered(target, record))

    def close(self) -> None:
        self._rows.close()


class _Numbered:
    """A record read as a row with its target's number in front."""

    def __init__(self, target: int, record: FrameRecord) -> None:
        self.target, self._record = target, record

    def __getattr__(self, name: str) -> object:
        return getattr(self._record, name)


def _cell(value: object) -> object:
    """Floats to 4 decimals (empty when NaN), booleans as 0/1."""
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.4f}"
    return value


def read_records(path: Path) -> list[dict[str, str]]:
    """Rows of a record CSV as dicts (for analysis and tests)."""
    with path.open(newline="") as f:
        return list(csv.DictReader(f))
