"""The ``hclt`` console entry point.

It imports nothing before its ``try``, so a Ctrl-C while the command's modules are still
loading gets the same one line as one during the run, never a traceback
(:mod:`hclt_cli.interrupts` holds one that lands inside an import until the import is
done).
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
        if interrupts.pending() and done.code in (0, None):  # the run ended before an owed Ctrl-C was handed back
            _interrupted_exit()
        raise
    if interrupts.pending():
        _interrupted_exit()


def _interrupted_exit() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # an owed Ctrl-C handed back now would cut the exit short
    sys.stderr.write("hclt: interrupted\n")
    sys.exit(130)
