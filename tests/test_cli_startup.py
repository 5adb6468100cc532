"""The ``hclt`` group loads a command's module only when that command runs, so that
``--version``, ``--help`` and a typo answer at once."""

from __future__ import annotations

import subprocess
import sys

import click

from hclt_cli.cli import COMMANDS, cli

HEAVY = ("cv2", "onnxruntime", "onnx", "matplotlib", "filterpy", "scipy")


def test_the_group_imports_no_heavy_library() -> None:
    probe = ("import sys; from hclt_cli.cli import main\n"
             f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))")
    loaded = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert loaded.stdout.strip() == ""


def test_every_listed_command_loads_under_its_name() -> None:
    ctx = click.Context(cli)
    for name in COMMANDS:
        command = cli.get_command(ctx, name)
        assert isinstance(command, click.Command) and command.name == name
    assert cli.get_command(ctx, "nosuch") is None


def test_help_lists_every_command_with_its_line() -> None:
    shown = subprocess.run([sys.executable, "-m", "hclt_cli", "--help"], capture_output=True, text=True, check=True)
    for name, (_, _, line) in COMMANDS.items():
        assert f"{name}  " in shown.stdout and line in shown.stdout
