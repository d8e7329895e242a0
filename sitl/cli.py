"""The ``sitl`` command's entry point (``.venv/bin/sitl``, ``python -m sitl.cli``): it answers Ctrl-C from its
first instant, before the command line's modules (numpy, JSBSim, pymavlink, ...) are imported.  A Ctrl-C while
they import (about 0.4 s) is noted and answered once they are in: one line and exit 130.

Exit codes: 0 when the command completed, 2 with one line on stderr for bad input, 3 when a child process of a
MAVLink run failed, 130 when interrupted (a run's part flown is still summarised; ``sitl.commands``). Once the
command has returned, its outputs are complete: a Ctrl-C while the interpreter shuts down is ignored, so it can
neither print a traceback nor turn a completed run's exit code into an interrupted one.
"""

from __future__ import annotations

import signal
import sys

EXIT_BAD_INPUT = 2
EXIT_LINK_FAILED = 3
EXIT_INTERRUPTED = 130


def main(argv: list[str] | None = None) -> int:
    # A Ctrl-C while the modules import is noted, not raised: raised inside an extension module's initialisation
    # it turned into that module's ImportError (a traceback), or left the interpreter to end by SIGINT after the
    # one line below (exit -2 instead of 130).
    # A process started with SIGINT ignored (a shell's background job) keeps ignoring it.
    interrupted: list[int] = []
    previous = signal.getsignal(signal.SIGINT)
    if previous is not signal.SIG_IGN:
        signal.signal(signal.SIGINT, lambda signum, _frame: interrupted.append(signum))
    try:
        from sitl.commands import main as run_command
    finally:
        if previous is not signal.SIG_IGN:
            signal.signal(signal.SIGINT, signal.default_int_handler if previous is None else previous)
    if interrupted:
        sys.stderr.write("interrupted while starting: nothing was flown or written\n")
        return EXIT_INTERRUPTED
    try:
        return run_command(argv)
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)


if __name__ == "__main__":
    sys.exit(main())
