"""The ``simulate`` console script: Ctrl-C while the command is still importing ends it
with one line and exit code 130 (analyze.entry says why and how)."""

from analyze.entry import run_command


def main() -> int:
    return run_command("simulate.cli", "simulate: interrupted at once; nothing written")
