"""The ``hclt`` console entry point.

It imports nothing before its ``try``, so a Ctrl-C while the command's modules are still
loading gets the same one line as one during the run, never a traceback
(:mod:`hclt_cli.interrupts` covers the places where Python would swallow it).
"""

import sys


def main() -> None:
    try:
        from hclt_cli import interrupts

        interrupts.install()
        from hclt_cli.cli import main as cli_main
    except KeyboardInterrupt:
        _interrupted_exit()
    if interrupts.pending():
        _interrupted_exit()
    try:
        cli_main()
    except SystemExit as done:
        if interrupts.pending() and done.code in (0, None):  # interrupted where it could not stop the run
            _interrupted_exit()
        raise


def _interrupted_exit() -> None:
    sys.stderr.write("hclt: interrupted\n")
    sys.exit(130)
