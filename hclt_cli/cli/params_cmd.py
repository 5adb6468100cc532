"""``hclt params``: every parameter, its default, the profile's value, its allowed range
and what it does."""

from __future__ import annotations

import sys

import click
from rich.console import Console
from rich.table import Table

from hclt_cli.params import describe, load_profile


@click.command("params")
@click.option("--device", default="pc", show_default=True, help="Show the values of this profile beside the defaults.")
def params(device: str) -> None:
    """List HCLT's parameters (names for --param and profile files)."""
    profile = load_profile(device)
    values = profile.params().as_dict()
    table = Table(title=f"HCLT parameters (profile {profile.name}: {profile.description})")
    for col in ("name", "default", profile.name, "range", "what it does"):
        table.add_column(col, overflow="fold")
    for group, name, default, allowed, doc in describe():
        value = values[group][name]
        shown = f"[bold]{value}[/]" if value != default else str(value)
        table.add_row(f"{group}.{name}", str(default), shown, allowed, doc)
    console = Console(width=None if sys.stdout.isatty() else 200)
    console.print(table)
    for rd, own in profile.per_rd.items():
        shown = ", ".join(f"{name} = {value}" for name, value in own.items())
        console.print(f"with --rd {rd}, profile {profile.name} sets {shown}")
