"""``hclt trax``: serve one hclt tracker over the TraX protocol, as the VOT toolkit
starts it (:mod:`hclt_cli.integrations.trax_server`); ``--ini`` prints the
``trackers.ini`` entry that does so.

A hybrid served here schedules on the modelled clock (the device profile's ``[costs]``)
and runs its distracted search inline, as in ``hclt eval``: the VOT toolkit compares
trackers by the boxes it stores, and those must be the same on a busy and an idle
machine. ``--param switching.clock=measured`` schedules on the wall clock instead, and
``--param recovery.worker=thread`` searches beside the loop."""

from __future__ import annotations

import os
import re
import shlex
import sys
from pathlib import Path

import click

from hclt_cli.api import TrackerHandle
from hclt_cli.cli.options import model_dir_option
from hclt_cli.errors import ConfigError, InputError
from hclt_cli.params import builtin_profiles, load_profile, parse_assignments, search_inline
from hclt_cli.trackers import HYBRID_PREFIX, TrackerBuilder, tracker_names


@click.command("trax")
@click.option("--tracker", "tracker", default=None, metavar="NAME",
              help="Any tracker of `hclt eval --trackers` (default: the device profile's hybrid).")
@click.option("--device", "device", default="pc", show_default=True,
              help="Device profile (pc, rk3588, or a .toml path).")
@click.option("--param", "params", multiple=True, metavar="NAME=VALUE",
              help="Override an HCLT parameter of an hclt:* tracker (repeatable).")
@model_dir_option
@click.option("--ini", "ini_label", default=None, metavar="LABEL",
              help="Print a VOT toolkit trackers.ini entry named LABEL that runs this command, and exit.")
def trax(tracker: str | None, device: str, params: tuple[str, ...], model_dir: Path | None,
         ini_label: str | None) -> None:
    """Track over TraX on stdin/stdout, for the VOT toolkit (protocol = trax)."""
    name = tracker or f"{HYBRID_PREFIX}{load_profile(device).params().runtime.rd}"
    overrides = parse_assignments(params)
    if ini_label is not None:
        _check_entry(ini_label, name, device, overrides, model_dir)
        click.echo(ini_entry(ini_label, name, device, params, model_dir))
        return
    from hclt_cli.integrations.trax_server import TRAX_ENV, Refused, serve

    if TRAX_ENV not in os.environ:
        raise InputError("hclt trax speaks TraX on stdin/stdout to the client that started it (the VOT "
                         "toolkit); `hclt trax --ini LABEL` prints the trackers.ini entry for it")
    try:
        serve(lambda: open_tracker(name, device, overrides, model_dir), name)
    except Refused:
        raise click.exceptions.Exit(2) from None  # the client has the reason; stderr is its log stream


def open_tracker(name: str, device: str, overrides: dict[str, str], model_dir: Path | None) -> TrackerHandle:
    """The tracker a TraX session gets: the library's, whose ``auto`` clock is the modelled
    one, with the distracted search inline (see the module docstring)."""
    return TrackerHandle(name, device=device, params=search_inline(overrides), model_dir=model_dir)


def _check_entry(label: str, name: str, device: str, overrides: dict[str, str], model_dir: Path | None) -> None:
    """The entry's label, tracker and parameters checked now, as the session would check
    them (without loading a network): an entry that fails would do so only inside the VOT
    toolkit's run. A label is one word: it becomes a section name of the INI file."""
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", label):
        raise InputError(f"--ini {label!r}: a label is letters, digits, '_', '-' or '.' (an INI section name)")
    builder = TrackerBuilder(model_dir, device, tuple(overrides.items()))
    if name.startswith(HYBRID_PREFIX):
        builder.hybrid_params(name)
    elif name not in tracker_names():
        raise ConfigError(f"unknown tracker {name!r}; `hclt eval --list` names them")
    else:
        load_profile(device).params(overrides)


def ini_entry(label: str, tracker: str, device: str, params: tuple[str, ...], model_dir: Path | None) -> str:
    """A ``trackers.ini`` section that starts ``hclt trax`` with this Python and these options
    (a profile file by its absolute path: the toolkit runs it from its own folder)."""
    if device not in builtin_profiles():
        device = str(Path(device).resolve())
    command = [sys.executable, "-m", "hclt_cli", "trax", "--tracker", tracker, "--device", device]
    for param in params:
        command += ["--param", param]
    if model_dir is not None:
        command += ["--model-dir", str(Path(model_dir).resolve())]
    return f"[{label}]\nlabel = {label}\nprotocol = trax\ncommand = {shlex.join(command)}\n"
