"""The ``hclt`` command: wires sources, the loop, detectors and sinks together.

Every user error (:class:`hclt_cli.errors.HcltError`) becomes one line on stderr and a
non-zero exit here, at the edge; nothing below prints or exits.
"""

from __future__ import annotations

import importlib
import os
import sys

# OpenCV's and FFmpeg's own log lines ("moov atom not found", dnn backend notes) would
# precede hclt's one-line errors; the user gets hclt's message instead. Set before cv2 is
# imported; a user's own setting wins.
os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

import click

from hclt_cli.errors import HcltError
from hclt_cli.version import __version__

COMMANDS: dict[str, tuple[str, str, str]] = {
    "bench": ("bench_cmd", "bench", "Benchmarks that hclt generates from real sequences."),
    "eval": ("eval_cmd", "eval_", "Evaluate trackers on every sequence below a dataset root."),
    "models": ("models_cmd", "models", "List, fetch and verify model weights."),
    "params": ("params_cmd", "params", "List HCLT's parameters (names for --param and profile files)."),
    "profile": ("profile_cmd", "profile", "Per-stage latency and FPS of a device profile."),
    "track": ("track_cmd", "track", "Track targets in a video, image folder, camera or stream."),
    "trax": ("trax_cmd", "trax", "Serve a tracker over TraX, for the VOT toolkit."),
    "tune": ("tune_cmd", "tune", "Search HCLT parameters on sequences with Ray Tune."),
}
"""Command name → (module under ``hclt_cli.cli``, attribute, one-line help for ``--help``)."""


class LazyGroup(click.Group):
    """A group that imports a command's module only when that command runs.

    The commands pull in onnxruntime, OpenCV, onnx and matplotlib; importing all
    of them for ``hclt --version``, ``--help`` or a mistyped option took seconds. The
    listing in ``--help`` reads the one-line help from :data:`COMMANDS` instead.
    """

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in COMMANDS:
            return None
        module_name, attribute, _ = COMMANDS[cmd_name]
        module = importlib.import_module(f"hclt_cli.cli.{module_name}")
        command = getattr(module, attribute)
        assert isinstance(command, click.Command)
        return command

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        with formatter.section("Commands"):
            formatter.write_dl([(name, COMMANDS[name][2]) for name in self.list_commands(ctx)])


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="hclt")
def cli() -> None:
    """hclt: fast, robust single-object tracking (Hybrid Closed-Loop Tracker)."""


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point: run the click group, turning user errors into one line."""
    try:
        code = cli.main(args=argv, prog_name="hclt", standalone_mode=False)
    except HcltError as err:
        click.echo(f"hclt: error: {err}", err=True)
        sys.exit(err.exit_code)
    except click.exceptions.Abort:
        click.echo("hclt: aborted", err=True)
        sys.exit(130)
    except click.UsageError as err:
        command = err.ctx.command_path if err.ctx else "hclt"
        click.echo(f"hclt: error: {err.format_message()} (see '{command} --help')", err=True)
        sys.exit(err.exit_code)
    except click.ClickException as err:
        click.echo(f"hclt: error: {err.format_message()}", err=True)
        sys.exit(err.exit_code)
    except KeyboardInterrupt:
        click.echo("hclt: interrupted", err=True)
        sys.exit(130)
    if isinstance(code, int) and code != 0:
        sys.exit(code)
