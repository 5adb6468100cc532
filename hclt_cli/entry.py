"""The ``hclt`` console entry point.

It imports nothing before its ``try``, so a Ctrl-C while the command's modules are still
loading gets the same one line as one during the run, never a traceback.
"""

import sys


def main() -> None:
    try:
        from hclt_cli.cli import main as cli_main
    except KeyboardInterrupt:
        sys.stderr.write("hclt: interrupted\n")
        sys.exit(130)
    cli_main()
