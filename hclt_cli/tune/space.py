"""The search space of ``hclt tune``: grids and ranges over parameters named as in
``hclt params``, from the command line or a TOML file::

    [grid]
    "switching.agree_iou" = [0.7, 0.8, 0.9]
    [range]
    "quality.beta" = [0.6, 0.9]      # low, high; both integers: an integer range

Every name and every grid value is checked against the parameters' own ranges before a
trial starts, so a typo fails at once, not on a worker an hour later.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hclt_cli.errors import ConfigError
from hclt_cli.params import HCLTParams, qualified_name

Value = float | int | str | bool


@dataclass
class SearchSpace:
    grid: dict[str, list[Value]] = field(default_factory=dict)
    """Each name's values, all tried (a grid's points multiply)."""
    ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    """Each name's ``(low, high)``, sampled: uniformly by ``random``, adaptively by ``optuna``."""

    @property
    def names(self) -> list[str]:
        return [*self.grid, *self.ranges]

    def qualified(self) -> SearchSpace:
        """The same space with every name written ``group.name``."""
        return SearchSpace({qualified_name(n): v for n, v in self.grid.items()},
                           {qualified_name(n): r for n, r in self.ranges.items()})

    def check(self, base: HCLTParams) -> None:
        """Every name known and every value allowed (checked on ``base``)."""
        if not self.names:
            raise ConfigError("nothing to search: give --grid NAME=V1,V2,... or --range NAME=LOW:HIGH or --space FILE")
        for name, values in self.grid.items():
            if not values:
                raise ConfigError(f"--grid {name}: no values")
            for value in values:
                base.with_values({name: value})
        for name, (low, high) in self.ranges.items():
            if not low < high:
                raise ConfigError(f"--range {name}: low ({low:g}) must be below high ({high:g})")
            base.with_values({name: low})
            base.with_values({name: high})


def parse_grid(text: str) -> tuple[str, list[Value]]:
    """``NAME=V1,V2,...`` → ``(NAME, [V1, V2, ...])`` with numbers as numbers."""
    name, values = _split(text, "--grid", "NAME=V1,V2,...")
    return name, [_number(v) for v in values.split(",") if v.strip()]


def parse_range(text: str) -> tuple[str, tuple[float, float]]:
    """``NAME=LOW:HIGH`` → ``(NAME, (LOW, HIGH))``."""
    name, bounds = _split(text, "--range", "NAME=LOW:HIGH")
    low, sep, high = bounds.partition(":")
    numbers = (_number(low), _number(high))
    if not sep or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in numbers):
        raise ConfigError(f"--range {text!r}: expected NAME=LOW:HIGH with two numbers")
    return name, (numbers[0], numbers[1])  # type: ignore[return-value]


def load_space(path: Path) -> SearchSpace:
    """A ``[grid]``/``[range]`` TOML file."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise ConfigError(f"cannot read search space {path}: {err}") from None
    unknown = set(data) - {"grid", "range"}
    if unknown:
        tables = ", ".join(sorted(unknown))
        raise ConfigError(f"search space {path.name}: unknown table(s) {tables}; use [grid], [range]")
    for table, form in (("grid", 'NAME = [V1, V2, ...]'), ("range", "NAME = [LOW, HIGH]")):
        if not isinstance(data.get(table, {}), dict):
            raise ConfigError(f"search space {path.name}: {table} must be a table [{table}] of {form}")
    space = SearchSpace()
    for name, values in data.get("grid", {}).items():
        if not isinstance(values, list):
            raise ConfigError(f"search space {path.name}: grid {name} must be a list of values")
        odd = next((v for v in values if not _scalar(v)), None)
        if odd is not None:
            raise ConfigError(f"search space {path.name}: grid {name}: {odd!r} is not a number, a word or "
                              "true/false (a trial's tracker name carries each value)")
        space.grid[name] = values
    for name, bounds in data.get("range", {}).items():
        if not (isinstance(bounds, list) and len(bounds) == 2 and all(_number_value(b) for b in bounds)):
            raise ConfigError(f"search space {path.name}: range {name} must be [low, high]")
        space.ranges[name] = (bounds[0], bounds[1])
    return space


def _number_value(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _scalar(value: Any) -> bool:
    """A value that ``hclt:<rd>[name=value,...]`` can carry: a number, true/false, or a
    word without the name's own separators."""
    if isinstance(value, str):
        return bool(value) and not any(c in value for c in ",[]= ")
    return isinstance(value, (int, float, bool))


def _split(text: str, option: str, form: str) -> tuple[str, str]:
    name, sep, rest = text.partition("=")
    if not sep or not name.strip() or not rest.strip():
        raise ConfigError(f"{option} {text!r}: expected {form}")
    return name.strip(), rest.strip()


def _number(text: str) -> Any:
    text = text.strip()
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)
