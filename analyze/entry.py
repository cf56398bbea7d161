"""The console scripts' entry: a command's imports (numpy, pandas, scipy, sympy) take a
second or more, and a Ctrl-C then must not print a traceback of wherever the import was
(and kill the process by the signal): from the script's first line, SIGINT and SIGTERM end
it at once with one line and exit code 130. Nothing has been written before the command's
own ``main`` runs, which then handles signals itself. Plain: ``simulate`` uses it too."""

from __future__ import annotations

import importlib
import os
import signal
import sys

EXIT_INTERRUPTED = 130


def run_command(module: str, interrupted: str) -> int:
    """``module``'s ``main()``, imported with SIGINT and SIGTERM ending the process with the
    line ``interrupted`` (exit 130) until it runs."""
    line = (interrupted + "\n").encode()

    def at_once(signum, frame):
        try:
            os.write(2, line)
        finally:
            os._exit(EXIT_INTERRUPTED)  # not an exception: an import may catch one, or leave it half-raised

    previous = {}
    for signum in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(signum) is not signal.SIG_IGN:  # started ignoring it (nohup, `&`): it stays ignored
            previous[signum] = signal.signal(signum, at_once)
    main = importlib.import_module(module).main
    try:
        for signum, handler in previous.items():  # from here the command's own handling (KeyboardInterrupt)
            signal.signal(signum, handler)
        return main()
    except KeyboardInterrupt:  # between the two: main() had not reached its own handler yet
        print(interrupted, file=sys.stderr)
        return EXIT_INTERRUPTED


def main() -> int:
    return run_command("analyze.cli", "analyze: interrupted")
