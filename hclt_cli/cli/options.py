"""Click options shared by several commands, so that a flag has one name, one help text
and one environment variable everywhere."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import click

from hclt_cli.modelstore.store import MODEL_DIR_ENV

F = TypeVar("F", bound=Callable[..., object])


def model_dir_option(command: F) -> F:
    """``--model-dir DIR`` (or ``HCLT_MODEL_DIR``), passed to the command as ``model_dir``.

    The store, not click, checks that the directory exists, so a bad value gives the
    same one-line error whether it came from the flag, the variable or the Python API.
    """
    return click.option(
        "--model-dir",
        type=click.Path(path_type=Path),
        envvar=MODEL_DIR_ENV,
        show_envvar=True,
        help="A folder of models, one sub-folder per model named as in `hclt models list` "
        "(the user cache's layout), searched before the user cache.",
    )(command)
