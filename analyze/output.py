"""Writing the analysis's files: each is written to a temporary file beside it and renamed
into place, so that a reader never sees one half-written."""

from __future__ import annotations

import argparse
import os
import re
import tempfile
from pathlib import Path

# C0 (newlines and tabs included: each string is one cell or one line), DEL, C1, the
# bidirectional overrides, and the lone surrogates that undecodable file names become
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\u200e\u200f\u202a-\u202e\u2066-\u2069\ud800-\udfff]")


def printable(text: object) -> str:
    """``text`` with its control characters written as escapes (``\\x1b``, ``\\u202e``): a
    terminal acts on them (a new window title, a cleared screen), XML 1.0 cannot hold most of
    them at all, and a lone surrogate cannot even be encoded. For every string that leaves
    the program as text: tables, messages, JUnit XML."""
    return _CONTROL.sub(lambda m: f"\\x{ord(m[0]):02x}" if ord(m[0]) < 0x100 else f"\\u{ord(m[0]):04x}", str(text))


MAX_MESSAGE = 1000  # characters of one error line; the rest is cut (a file may claim 200,000 names)


def one_line(message: object) -> str:
    """An error message as one printable line of at most ``MAX_MESSAGE`` characters,
    whatever the user typed or a file holds."""
    line = printable(" ".join(str(message).splitlines()))
    return line if len(line) <= MAX_MESSAGE else f"{line[:MAX_MESSAGE - 30]}... ({len(line)} characters)"


class CommandParser(argparse.ArgumentParser):
    """argparse, with its errors on one line and without the usage block, exit 2 (bad
    input): the parser of the analyze and simulate commands and of their subcommands."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {one_line(message)}\n")


def shown(value: object) -> str:
    """``repr(value)`` for a message, its nesting and length bounded (``reprlib``): a value
    from a file may be nested thousands deep, or hold a million items."""
    import reprlib

    bounded = reprlib.Repr()
    bounded.maxlevel, bounded.maxstring, bounded.maxother, bounded.maxlong = 3, 60, 60, 40
    return bounded.repr(value)


def quiet_numerics() -> None:
    """No numpy floating-point warnings on a command's stderr (``overflow encountered in
    exp``, with a source line of a generated module): a value that overflows is recorded as
    inf and reported as such (a failed run, a NaN shown as –), and the warning's two lines
    would say nothing more to the user. Also for ``simulate sweep``'s workers."""
    import warnings

    warnings.filterwarnings("ignore", category=RuntimeWarning)


class OutputError(ValueError):
    """The output folder cannot be written; the message names it."""


def write_atomic(path: Path, data: bytes) -> None:
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "wb") as stream:
            stream.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)  # as an ordinary open() would have made it
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
