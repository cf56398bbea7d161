"""Numbers and messages as people read them, on both sides (``simulate`` uses these too:
nothing here imports more than the standard library, but for ``progress_bar``'s tqdm when
one is made).

    >>> number(89.62308440418708), count(20000), shorten("the 8x8 system is singular", 20)
    ('89.6231', '20,000', 'the 8x8 system is…')
"""

from __future__ import annotations

import math

DIGITS = 6  # significant digits of a float in a message: t=89.6231
REASON_WIDTH = 100  # characters of a failed run's reason on a progress line


def number(value, digits: int = DIGITS) -> str:
    """A float in a message, rounded: 89.62308440418708 -> '89.6231', 1e-05 -> '1e-05'."""
    try:
        return f"{float(value):.{digits}g}"
    except (TypeError, ValueError):
        return str(value)


def numbers(values, digits: int = DIGITS) -> str:
    """A list of floats in a message, each rounded: '[1, 0.333333, nan]'."""
    return "[" + ", ".join(number(v, digits) for v in values) + "]"


def count(value) -> str:
    """A count with thousands separators: 20000 -> '20,000' (never '2e+04')."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{round(value):,}"


def shorten(text: str, width: int) -> str:
    """``text`` in at most ``width`` characters, cut at a space (never inside a word) and
    ended with '…' when it is cut; a first word longer than ``width`` is cut there."""
    text = " ".join(str(text).split())
    if len(text) <= width:
        return text
    cut = text[:width - 1]  # room for the '…'
    if not text[width - 1].isspace() and " " in cut:  # the cut falls inside a word: back to its start
        cut = cut.rsplit(" ", 1)[0]
    return cut.rstrip(" ,;:") + "…"


def progress_bar(total: int | None, desc: str, unit: str, progress: bool | None = None, delay: float = 0.0):
    """A tqdm bar on stderr, shown where ``progress`` is True, hidden where it is False and,
    where it is None (the commands' choice, as ``simulate study``'s), shown only when stderr
    is a terminal: a script's stderr keeps its one line per error. ``delay``: shown only
    from the first update that many seconds on (quick work says nothing)."""
    from tqdm import tqdm  # on first use: ``simulate --help`` loads no tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=None if progress is None else not progress, delay=delay)
