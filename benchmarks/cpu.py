"""CPU time (user + sys, as ``time`` reports it) and wall time of a command in a fresh
process, its whole process tree included: on a shared machine the wall time of a run
depends on what else runs, its CPU time much less.

The command runs as the only child of a launcher that makes itself the child subreaper
(Linux's ``PR_SET_CHILD_SUBREAPER``): a process of the tree that outlives its parent (a
worker pool's forkserver, say) is handed to the launcher, which waits for every one of them
before it reads ``getrusage(RUSAGE_CHILDREN)``, so that no descendant's CPU time is lost."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import dataclass

LAUNCHER = """
import ctypes, os, resource, subprocess, sys
PR_SET_CHILD_SUBREAPER = 36
ctypes.CDLL(None, use_errno=True).prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0)
done = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
while True:  # the orphans handed to this process, if any
    try:
        os.wait()
    except ChildProcessError:
        break
usage = resource.getrusage(resource.RUSAGE_CHILDREN)
if done.returncode:
    sys.stderr.buffer.write(done.stderr[-4000:])
    sys.exit(done.returncode)
print(usage.ru_utime + usage.ru_stime)
"""


@dataclass(frozen=True)
class Cost:
    cpu: float  # s, user + sys of the whole process tree
    wall: float  # s


def cost(command: list[str], env: dict[str, str] | None = None, cwd=None) -> Cost:
    """The ``Cost`` of ``command``, run to completion in a fresh process (raises if it fails)."""
    started = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", LAUNCHER, *command], capture_output=True, text=True, cwd=cwd,
                          env=None if env is None else os.environ | env)
    wall = time.perf_counter() - started
    if done.returncode:
        raise RuntimeError(f"{' '.join(command)} failed ({done.returncode}): {done.stderr[-2000:]}")
    return Cost(cpu=float(done.stdout.split()[-1]), wall=wall)
