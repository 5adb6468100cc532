"""The ``hclt`` group loads a command's module only when that command runs, so that
``--version``, ``--help`` and a typo answer at once."""

from __future__ import annotations

import os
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


# Records the telemetry switch as onnxruntime's own import starts, i.e. what its native
# library reads when it loads.
_SWITCH_AT_IMPORT = r'''
import importlib.abc, os, sys
seen = []
class Watch(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "onnxruntime" and not seen:
            seen.append(os.environ.get("ORT_DISABLE_TELEMETRY"))
        return None
sys.meta_path.insert(0, Watch())
import hclt_cli.runtime.onnx
print(seen[0] if seen else "onnxruntime not imported")
'''


def test_onnxruntime_writes_no_device_id_or_telemetry_for_hclt(tmp_path):
    """Imported bare, onnxruntime (official builds) writes Microsoft/DeveloperTools/.onnxruntime/
    (a device id and a telemetry database) below ``$XDG_CACHE_HOME``, else ``~/.cache``,
    unless ``ORT_DISABLE_TELEMETRY=1`` is set before it loads. hclt sets it, unless the user
    set it already. Whether onnxruntime writes when allowed depends on the host (some hosts'
    builds skip it), so the switch itself is checked as onnxruntime loads, and the home and
    cache folders are checked to stay empty."""
    env = {k: v for k, v in os.environ.items() if k not in ("ORT_DISABLE_TELEMETRY", "XDG_CACHE_HOME")}
    for case, cache in (("quiet", "home"), ("asked", "home"), ("quiet_xdg", "xdg"), ("asked_xdg", "xdg")):
        run_env = {**env, "HOME": str(tmp_path / case)}
        if cache == "xdg":
            run_env["XDG_CACHE_HOME"] = str(tmp_path / case / "xdg")
        if case.startswith("asked"):
            run_env["ORT_DISABLE_TELEMETRY"] = "0"
        shown = subprocess.run([sys.executable, "-c", _SWITCH_AT_IMPORT], env=run_env,
                               capture_output=True, text=True, check=True)
        assert shown.stdout.strip() == ("0" if case.startswith("asked") else "1"), (case, shown.stdout)
        if case.startswith("quiet"):
            written = [p.relative_to(tmp_path / case) for p in (tmp_path / case).rglob("*")]
            assert written == [], written
