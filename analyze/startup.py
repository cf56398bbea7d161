"""The ``simulate`` and ``analyze`` commands' entry points: Ctrl-C (or SIGTERM) while the
command is still importing its modules ends it at once with one line and exit code 130,
instead of a ``KeyboardInterrupt`` traceback (or death by the signal). The handler goes in
as this module is imported, before the heavy imports (numpy, pandas, the models), and is
taken out again before the command runs, which handles signals its own way
(``simulate.cli``'s safe points, ``analyze.cli``'s ``KeyboardInterrupt``). Nothing but this
module and ``signal`` is imported first. The commands' stderr gets no numpy warnings either
(``quiet_numerics``).
"""

from __future__ import annotations

import importlib
import os
import signal
import sys

EXIT_INTERRUPTED = 130
SIGNALS = (signal.SIGINT, signal.SIGTERM)
_program = [os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else "driftlab"]


def _interrupted(signum, frame):
    os.write(2, f"{_program[0]}: interrupted at once; nothing written\n".encode())
    os._exit(EXIT_INTERRUPTED)  # nothing was started: no clean-up is due


_previous = {signum: signal.signal(signum, _interrupted) for signum in SIGNALS}


def run(program: str, module: str) -> int:
    """``module.main()`` for the command ``program``, imported under the handler above."""
    _program[0] = program
    signal.signal(signal.SIGINT, _interrupted)  # (again, for a second command in one process)
    signal.signal(signal.SIGTERM, _interrupted)
    main = importlib.import_module(module).main
    for signum, handler in _previous.items():
        signal.signal(signum, handler)
    from analyze.output import quiet_numerics

    quiet_numerics()
    status = main()
    for signum in SIGNALS:  # the command is done: a signal during the interpreter's exit must not replace its status
        signal.signal(signum, signal.SIG_IGN)
    return status


def simulate() -> int:
    return run("simulate", "simulate.cli")


def analyze() -> int:
    return run("analyze", "analyze.cli")
