"""Residual bounds as a file: which runs must keep which residual below what, checked
against their recordings (``analyze check``, the pytest plugin, ``analyze.assert_bounds``).

A bounds file is TOML, a list of ``[[bound]]`` tables (docs/bounds.md)::

    [[bound]]
    model = "crane"                 # a model's name, or "*"
    formulation = "projection"      # optional, as are method, backend and rtol
    residual = "cable_residual"     # or "*" (every residual of the run), or a reference error ("tension_error")
    max = "1e-12"                   # a number, or an expression of rtol, atol and T
    growth_max = 1.2                # optional: the growth law's exponent at most this

    >>> import analyze
    >>> bounds = analyze.load_bounds("tests/bounds.toml")
    >>> checks = analyze.check(analyze.load_each(["recordings/"]), bounds)
    >>> [c.describe() for c in checks if not c.holds]
    >>> analyze.assert_bounds("run.mcap", {"position_residual": "50 * rtol"})

What is checked is what ``analyze.measure`` finds in a run: per residual max |r|, the
final r and the growth law of its envelope (exponent p); the reaction error against a
reference solution where one applies; and, where a bound asks, max |r| over each quarter
of the run (from ``analyze.residuals``). The expressions go through the project's safe
evaluator (``analyze.expressions``): a bounds file is data, never code.
"""

from __future__ import annotations

import math
import os
import stat
import sys
import tomllib
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from analyze.drift import Drift, measure, residuals
from analyze.expressions import Expression, ExpressionError, parse
from analyze.output import OutputError, printable, shown, write_atomic
from analyze.recordings import Recording, load

SELECTORS = ("model", "formulation", "method", "backend")  # each: a value of the run record, or "*"
# also "options", a table: the formulation's options (the run record's "option.<name>" entries)
EXPRESSION_NAMES = {"rtol": "rtol", "atol": "atol", "T": "duration"}  # name -> the run record's entry
# the former name of the one reference error there was (a reaction against its closed form): it
# stands for the run's reference errors of a reaction, whatever their names
REACTION_ERROR = "reaction_error"
ANY = "*"
STATUS = "status"  # the residual and quantity of the check that a run finished as expected


@dataclass(frozen=True)
class Quantity:
    """What a limit key bounds."""

    measured: str  # what is measured, for messages
    upper: bool  # the limit is an upper bound (else a lower one)
    scaled: bool  # the limit is an expression of EXPRESSION_NAMES (else a plain number)
    ratio: bool  # the margin is limit / measured (or its inverse for a lower bound), else their difference


# The quarter limits read max |r| over each quarter of the run: where the growth exponent over the
# whole run is misled by a start-up transient (a residual that rises, then stays bounded), the
# quarters still tell bounded from growing.
QUANTITIES = {
    "max": Quantity("max |r|", upper=True, scaled=True, ratio=True),
    "final": Quantity("|r| at the end", upper=True, scaled=True, ratio=True),
    "growth_max": Quantity("growth exponent p", upper=True, scaled=False, ratio=False),
    "growth_min": Quantity("growth exponent p", upper=False, scaled=False, ratio=False),
    "quarter_growth_max": Quantity("max |r| in a later quarter / in the first", upper=True, scaled=False, ratio=True),
    "quarter_growth_min": Quantity("max |r| in the last quarter / in the first", upper=False, scaled=False, ratio=True),
    "last_quarter_min": Quantity("max |r| in the last quarter", upper=False, scaled=True, ratio=True),
}
REFERENCE_QUANTITIES = ("max", "final")  # a reference error has no growth law and no quarters
KEYS = (*SELECTORS, "options", "rtol", "residual", *QUANTITIES, "expect", "why", "may_match_nothing")


class BoundsError(ValueError):
    """A bounds file, or a bound, that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class Bound:
    """One ``[[bound]]`` table: which runs (the selectors), which residual, which limits."""

    where: str  # "tests/bounds.toml: bound[3]", for messages
    number: int  # its place in the file (3), from 1
    select: tuple[tuple[str, str], ...]  # (selector, required value); absent selectors match any run
    options: tuple[tuple[str, str | float], ...]  # (formulation option, required value)
    rtols: tuple[float, ...] | None  # only runs at these tolerances; None: any
    residual: str  # a drift measure's name, a reference error's, ANY, or REACTION_ERROR
    limits: tuple[tuple[str, Expression | float], ...]  # (a key of QUANTITIES, its expression or number)
    expect: str  # "ok"; or "failed" for a run that must fail (nothing measured then)
    why: str
    may_match_nothing: bool = False  # else a bound that selects no recording is an error (a typo, most likely)

    def applies_to(self, recording: Recording) -> bool:
        described = _described(recording)
        if any(described[key] != value for key, value in self.select):
            return False
        if not all(_same(recording.metadata.get(f"option.{name}"), value) for name, value in self.options):
            return False
        if self.rtols is None:
            return True
        rtol = _number(recording.metadata.get("rtol"))
        return rtol is not None and any(math.isclose(rtol, r, rel_tol=1e-9) for r in self.rtols)

    @property
    def label(self) -> str:
        """The selectors and the residual, as a test name's words: crane-acceleration-cable_residual."""
        options = (f"{name}-{value if isinstance(value, str) else f'{value:g}'}" for name, value in self.options)
        return "-".join([*(value for _, value in self.select), *options,
                         "expect-failed" if self.expect == "failed" else self.residual.replace(ANY, "all-residuals")])


def _described(recording: Recording) -> dict[str, str]:
    return {"model": recording.model, "formulation": recording.formulation,
            "method": recording.metadata.get("method", ""), "backend": recording.metadata.get("backend", "")}


def _same(recorded: str | None, wanted: str | float) -> bool:
    """A recorded option (always text) is the wanted one: as numbers if the wanted one is a number."""
    return recorded == wanted if isinstance(wanted, str) else _number(recorded) == wanted


def _number(text) -> float | None:
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


# -- reading a bounds file ------------------------------------------------------------------

def load_bounds(path: str | Path) -> list[Bound]:
    """Every bound of a TOML bounds file; ``BoundsError`` naming the file and key if any is wrong."""
    path = Path(path)
    try:
        table = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise BoundsError(f"{path}: cannot read: {error.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise BoundsError(f"{path}: not valid TOML: {error}") from None
    except RecursionError:  # tomllib parses nested arrays and tables by recursion
        raise BoundsError(f"{path}: not valid TOML: nested too deeply") from None
    unknown = sorted(set(table) - {"bound"})
    if unknown:
        raise BoundsError(f"{path}: unknown key {unknown[0]!r} (a bounds file holds [[bound]] tables)")
    rows = table.get("bound")
    if not isinstance(rows, list) or not rows:
        raise BoundsError(f"{path}: no [[bound]] tables")
    return [parse_bound(row, str(path), number) for number, row in enumerate(rows, start=1)]


def parse_bound(row: Mapping, source: str, number: int) -> Bound:
    """The ``number``-th bound of ``source`` (a file's name) from its table, as TOML gives it."""
    where = f"{source}: bound[{number}]"
    if not isinstance(row, Mapping):
        raise BoundsError(f"{where}: is not a table")
    unknown = sorted(set(row) - set(KEYS))
    if unknown:
        raise BoundsError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(KEYS)})")
    for key in (*SELECTORS, "residual", "expect", "why"):
        if key in row and not (isinstance(row[key], str) and row[key]):
            raise BoundsError(f"{where}.{key}: must be a non-empty string, got {shown(row[key])}")
    if "model" not in row:
        raise BoundsError(f"{where}: no 'model' (a model's name, or \"*\" for any)")
    if not isinstance(row.get("may_match_nothing", False), bool):
        raise BoundsError(f"{where}.may_match_nothing: must be true or false, got {shown(row['may_match_nothing'])}")
    expect = row.get("expect", "ok")
    if expect not in ("ok", "failed"):
        raise BoundsError(f"{where}.expect: must be \"ok\" or \"failed\", got {shown(expect)}")
    limits = tuple((key, _limit(key, row[key], f"{where}.{key}")) for key in QUANTITIES if key in row)
    residual = row.get("residual")
    _check_limits(where, expect, residual, [key for key, _ in limits])
    select = tuple((key, row[key]) for key in SELECTORS if row.get(key, ANY) != ANY)
    return Bound(where=where, number=number, select=select,
                 options=_options(row.get("options", {}), f"{where}.options"),
                 rtols=_rtols(row["rtol"], f"{where}.rtol") if "rtol" in row else None,
                 residual=residual or ANY, limits=limits, expect=expect, why=row.get("why", ""),
                 may_match_nothing=row.get("may_match_nothing", False))


def _check_limits(where: str, expect: str, residual: str | None, keys: list[str]) -> None:
    """A bound says something, and only what can be measured."""
    if expect == "failed":
        if residual or keys:
            raise BoundsError(f"{where}: expect = \"failed\" takes no residual or limit (a failed run is not measured)")
        return
    if residual is None:
        raise BoundsError(f"{where}: no 'residual' (a residual's name, \"*\", or a reference error's)")
    if not keys:
        raise BoundsError(f"{where}: no limit (one of {', '.join(QUANTITIES)})")
    if residual == REACTION_ERROR and not set(keys) <= set(REFERENCE_QUANTITIES):
        wrong = next(key for key in keys if key not in REFERENCE_QUANTITIES)
        raise BoundsError(f"{where}.{wrong}: the reaction error is bounded by max and final only")


def _limit(key: str, value, where: str) -> Expression | float:
    """A scaled limit: a number or an expression of ``EXPRESSION_NAMES``; any other: a number."""
    return _expression_limit(value, where) if QUANTITIES[key].scaled else _number_limit(value, where,
                                                                                        QUANTITIES[key].ratio)


def _expression_limit(value, where: str) -> Expression:
    """Parsed now, evaluated per run; a constant one is checked now."""
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise BoundsError(f"{where}: must be a number or an expression string, got {shown(value)}")
    try:
        expression = parse(value if isinstance(value, str) else repr(float(value)), names=EXPRESSION_NAMES)
    except ExpressionError as error:
        raise BoundsError(f"{where}: {error}") from None
    if not expression.names:
        _limit_value(expression, {}, where)
    return expression


def _number_limit(value, where: str, factor: bool) -> float:
    """An exponent (any finite number) or a factor (> 0)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or (factor and value <= 0):
        raise BoundsError(f"{where}: must be a finite number{' > 0' if factor else ''}, got {shown(value)}")
    return float(value)


def _limit_value(expression: Expression, values: Mapping[str, float], where: str) -> float:
    value = float(expression.evaluate(values))
    if not (math.isfinite(value) and value >= 0):
        shown = ", ".join(f"{k} = {v:g}" for k, v in values.items())
        raise BoundsError(f"{where}: {expression.text!r} is {value:g}{f' at {shown}' if shown else ''}"
                          f" (a bound must be a finite number >= 0)")
    return value


def _options(table, where: str) -> tuple[tuple[str, str | float], ...]:
    if not isinstance(table, Mapping):
        raise BoundsError(f"{where}: must be a table of option = value, got {shown(table)}")
    for name, value in table.items():
        if isinstance(value, bool) or not isinstance(value, (str, int, float)):
            raise BoundsError(f"{where}.{name}: must be a string or a number, got {shown(value)}")
    return tuple((name, value if isinstance(value, str) else float(value)) for name, value in sorted(table.items()))


def _rtols(value, where: str) -> tuple[float, ...]:
    values = value if isinstance(value, list) else [value]
    if not values or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0 for v in values):
        raise BoundsError(f"{where}: must be a tolerance or a list of them (numbers > 0), got {shown(value)}")
    return tuple(float(v) for v in values)


# -- checking recordings against bounds -----------------------------------------------------

@dataclass(frozen=True)
class Check:
    """One limit of one bound on one residual of one run, and whether the run kept it."""

    path: Path  # the recording
    bound: Bound
    residual: str  # the drift measure, the reference error (as the bound names it), or STATUS
    quantity: str  # a key of QUANTITIES, or STATUS
    expression: str  # the limit as written ("50 * rtol"; "ok" / "failed" for the status)
    limit: float | str  # its value for this run
    measured: float | str | None  # None: not measurable (no samples, no growth law fitted)
    holds: bool

    @property
    def margin(self) -> float | None:
        """How far inside its limit the run stayed: for sizes and factors the ratio
        limit / measured (measured / limit for a lower bound; 2: half the bound used), for
        the growth exponent the difference in p. Below 1 (ratios) or 0 (differences) the
        limit is exceeded; None for the status and what was not measured."""
        if self.quantity == STATUS or self.measured is None:
            return None
        quantity = QUANTITIES[self.quantity]
        inside, outside = (self.limit, self.measured) if quantity.upper else (self.measured, self.limit)
        if not quantity.ratio:
            return inside - outside
        return math.inf if outside == 0 else inside / outside

    def describe(self) -> str:
        """One line: what was measured against what, and whether it holds."""
        name = self.path.name
        if self.quantity == STATUS:
            return (f"{name}: status {self.measured!r}, expected {self.limit!r} ({self.bound.where})"
                    if not self.holds else f"{name}: status {self.measured!r} as expected ({self.bound.where})")
        quantity = QUANTITIES[self.quantity]
        if self.measured is None:
            return f"{name}: {self.residual}: {quantity.measured} not measurable ({self.bound.where}.{self.quantity})"
        sign = {(True, True): "<=", (True, False): ">", (False, True): ">=", (False, False): "<"}[quantity.upper,
                                                                                                  self.holds]
        plain = _number(self.expression) is not None
        limit = f"{self.limit:.3g}" if plain else f"{self.expression} = {self.limit:.3g}"
        return (f"{name}: {self.residual}: {quantity.measured} {self.measured:.3g} {sign} {limit}"
                f" ({self.bound.where}.{self.quantity})")

    def as_dict(self) -> dict:
        """JSON-ready: an infinite value (a ratio to 0) becomes None."""
        def finite(value):
            return None if isinstance(value, float) and not math.isfinite(value) else value

        return {"file": str(self.path), "bound": self.bound.where, "residual": self.residual,
                "quantity": self.quantity, "expression": self.expression, "limit": self.limit,
                "measured": finite(self.measured), "margin": finite(self.margin), "holds": self.holds}


def check(recordings: Iterable[Recording], bounds: list[Bound],
          unmatched: list[tuple[Bound, str]] | None = None) -> list[Check]:
    """Every recording against every bound that applies to it, one run in memory at a
    time (``load_each``). ``BoundsError`` for a bound whose residual none of the runs it
    applies to has, or that selects no recording at all (a typo, most likely; unless it
    says ``may_match_nothing``), or a limit that cannot be evaluated for a run. Given a
    list ``unmatched``, the bounds that select nothing go there instead, with their messages."""
    checks: list[Check] = []
    found: dict[str, set[str]] = {}  # per bound that applied to some run: the residuals those runs have
    models: set[str] = set()
    for recording in recordings:
        models.add(recording.model)
        applicable = [bound for bound in bounds if bound.applies_to(recording)]
        if not applicable:
            continue
        drift = measure(recording)
        for bound in applicable:
            found.setdefault(bound.where, set()).update(_measured_names(recording, drift))
        checks.extend(check_run(recording, applicable, drift))
        del recording, drift  # before the next file is read
    for bound in bounds:
        names = found.get(bound.where)
        if names is not None and bound.expect == "ok" and bound.residual != ANY and bound.residual not in names:
            raise BoundsError(f"{bound.where}.residual: no recording it applies to has {bound.residual!r}"
                              f" (they have: {', '.join(sorted(names)) or 'none'})")
    nothing = [(bound, _selects_nothing(bound, models)) for bound in bounds
               if bound.where not in found and not bound.may_match_nothing]
    if nothing and unmatched is None:
        raise BoundsError(nothing[0][1])
    if unmatched is not None:
        unmatched.extend(nothing)
    return checks


def _selects_nothing(bound: Bound, models: set[str]) -> str:
    selectors = [f"{key} = {value!r}" for key, value in bound.select] + \
        [f"options.{name} = {value!r}" for name, value in bound.options] + \
        ([f"rtol = {list(bound.rtols)}"] if bound.rtols is not None else [])
    return (f"{bound.where}: selects no recording ({', '.join(selectors) or 'any run'}; the recordings' models: "
            f"{', '.join(sorted(models)) or 'none'}); add may_match_nothing = true if it may")


def check_run(recording: Recording, bounds: list[Bound], drift: Drift | None = None) -> list[Check]:
    """One run against ``bounds`` (those that do not apply to it are skipped); ``drift``:
    its ``measure``, if already taken."""
    applicable = [bound for bound in bounds if bound.applies_to(recording)]
    if not applicable:
        return []
    drift = drift or measure(recording)
    quarters = _Quarters(recording)
    return [check for bound in applicable for check in _bound_checks(recording, bound, drift, quarters)]


def _measured_names(recording: Recording, drift: Drift) -> set[str]:
    alias = {REACTION_ERROR} if _reaction_errors(recording, drift) else set()
    return set(drift.residuals) | set(drift.references) | alias


def _reaction_errors(recording: Recording, drift: Drift) -> list[str]:
    """What REACTION_ERROR stands for in a run: its reference errors of a reaction."""
    reactions = {reaction.name for reaction in recording.description.reactions}
    return [name for name, error in drift.references.items() if error["field"] in reactions]


def _named(bound: Bound, recording: Recording, drift: Drift) -> list[tuple[str, str]]:
    """(name in the check, name measured) of what ``bound`` bounds in this run."""
    if bound.residual == ANY:
        return [(name, name) for name in drift.residuals]
    if bound.residual == REACTION_ERROR and REACTION_ERROR not in drift.references:
        errors = _reaction_errors(recording, drift)
        return [(REACTION_ERROR if len(errors) == 1 else name, name) for name in errors]
    return [(bound.residual, bound.residual)]


def _bound_checks(recording: Recording, bound: Bound, drift: Drift, quarters: _Quarters) -> list[Check]:
    if bound.expect == "failed" or recording.status != "ok":  # a run that did not finish has nothing to measure
        status = recording.status or "unknown"
        holds = status == bound.expect
        shown = status if holds or not recording.reason else f"{status}: {recording.reason}"  # why, where it matters
        return [Check(recording.path, bound, STATUS, STATUS, bound.expect, bound.expect, shown, holds)]
    checks = []
    for label, name in _named(bound, recording, drift):
        stats = drift.references.get(name) or drift.residuals.get(name)
        if stats is None:  # not this run's (another run the bound applies to has it)
            continue
        for key, limit in bound.limits:
            where = f"{recording.path}: {bound.where}.{key}"
            if name in drift.references and key not in REFERENCE_QUANTITIES:
                raise BoundsError(f"{bound.where}.{key}: {name!r} is a reference error, bounded by max and final only")
            value = limit if not isinstance(limit, Expression) else \
                _limit_value(limit, _expression_values(recording, limit, where), where)
            measured = _measured(key, stats, lambda: quarters.of(name))
            holds = measured is not None and (measured <= value if QUANTITIES[key].upper else measured >= value)
            text = limit.text if isinstance(limit, Expression) else repr(limit)
            checks.append(Check(recording.path, bound, label, key, text, value, measured, holds))
    return checks


def _measured(key: str, stats: dict, quarters) -> float | None:
    """The value that limit ``key`` bounds, from a residual's (or a reference error's) stats;
    ``quarters()``: max |r| over each quarter of the run. None where it cannot be measured."""
    if key in ("max", "final"):
        value = stats[key]
        return None if value is None or not math.isfinite(value) else abs(value)
    if key in ("growth_max", "growth_min"):
        law = stats["growth"]
        return law.p if law is not None and math.isfinite(law.p) else None
    peaks = quarters()
    if peaks is None:
        return None
    first, *later = peaks
    if key == "last_quarter_min":
        return later[-1]
    grown = max(later) if key == "quarter_growth_max" else later[-1]
    return grown / first if first > 0 else (math.inf if grown > 0 else 1.0)  # a residual that stays 0 does not grow


class _Quarters:
    """max |r| over each quarter [iT/4, (i+1)T/4] of a run, per residual; the columns are
    recomputed (``analyze.residuals``) only if a bound asks, once per run."""

    def __init__(self, recording: Recording):
        self.recording, self.frame = recording, None

    def of(self, name: str) -> list[float] | None:
        if self.frame is None:
            self.frame = residuals(self.recording)
        if name not in self.frame or len(self.frame) < 2:
            return None
        t, r = self.frame["t"].to_numpy(), np.abs(self.frame[name].to_numpy())
        span = t[-1]
        inside = [(t >= i * span / 4) & (t <= (i + 1) * span / 4) for i in range(4)]
        if not all(rows.any() for rows in inside) or not np.isfinite(r).all():
            return None
        return [float(np.max(r[rows])) for rows in inside]


def _expression_values(recording: Recording, expression: Expression, where: str) -> dict[str, float]:
    """rtol, atol and T (the run's duration) as the run record gives them, those the expression uses."""
    values = {}
    for name in sorted(expression.names):
        value = _number(recording.metadata.get(EXPRESSION_NAMES[name]))
        if value is None:
            raise BoundsError(f"{where} uses {name}, and the recording gives no {EXPRESSION_NAMES[name]!r}")
        values[name] = value
    return values


# -- the checks as a table, and as JUnit XML for CI systems -----------------------------------

def _shown(value) -> str:
    if value is None:
        return "-"
    return value if isinstance(value, str) else f"{value:.3g}"


def _shown_margin(check: Check) -> str:
    margin = check.margin
    if margin is None:
        return "-"
    return f"x{margin:.3g}" if QUANTITIES[check.quantity].ratio else f"{margin:+.2f}"


def checks_table(checks: list[Check]) -> str:
    """One row per check: file, bound, residual, limit, measured, margin, and whether it holds."""
    if not checks:
        return "no bound applies to any of the recordings"
    rows = [{"file": check.path.name, "bound": f"bound[{check.bound.number}]", "residual": check.residual,
             "quantity": check.quantity, "limit": _shown(check.limit),
             "expression": check.expression if _number(check.expression) is None else "",
             "measured": _shown(check.measured), "margin": _shown_margin(check),
             "result": "holds" if check.holds else "EXCEEDED"} for check in checks]
    rows = [{key: printable(value) for key, value in row.items()} for row in rows]
    return pd.DataFrame(rows).to_string(index=False)


JUNIT_HEAD = b"<?xml version='1.0' encoding='utf-8'?>\n<testsuites><testsuite name=\"analyze check\""


def junit_target(path: str | Path) -> str:
    """How ``write_junit_xml`` will write to ``path``: ``"stdout"`` (``-``), ``"stream"`` (a
    character device or a FIFO, written in place) or ``"file"`` (new, or a JUnit file this
    command wrote before, replaced atomically). Anything else there is refused
    (``OutputError``): a forgotten option value would otherwise turn a recording into XML."""
    if str(path) == "-":
        return "stdout"
    path = Path(path)
    try:
        status = path.stat()
    except FileNotFoundError:
        if not path.parent.is_dir():
            raise OutputError(f"{path}: cannot write the JUnit XML: no such folder {path.parent}") from None
        return "file"
    except OSError as error:
        raise OutputError(f"{path}: cannot write the JUnit XML: {error.strerror or error}") from None
    if stat.S_ISCHR(status.st_mode) or stat.S_ISFIFO(status.st_mode):
        return "stream"
    if stat.S_ISREG(status.st_mode):
        try:
            with path.open("rb") as file:
                if file.read(len(JUNIT_HEAD)) == JUNIT_HEAD:
                    return "file"
        except OSError as error:
            raise OutputError(f"{path}: cannot write the JUnit XML: {error.strerror or error}") from None
    raise OutputError(f"{path}: exists and is not a JUnit file written by analyze check: not replaced")


def write_junit_xml(checks: list[Check], path: str | Path) -> None:
    """The checks as a JUnit XML test suite (one test case per check), written atomically
    to a file, as a stream to stdout (``-``), a character device or a FIFO (``junit_target``)."""
    target = junit_target(path)
    suite = ET.Element("testsuite", name="analyze check", tests=str(len(checks)),
                       failures=str(sum(not check.holds for check in checks)), errors="0", skipped="0")
    for check in checks:
        case = ET.SubElement(suite, "testcase", classname=printable(check.path.name),
                             name=printable(f"bound[{check.bound.number}] {check.residual} {check.quantity}"))
        if not check.holds:
            ET.SubElement(case, "failure", message=printable(check.describe())).text = printable(check.describe())
    document = ET.Element("testsuites")
    document.append(suite)
    data = ET.tostring(document, encoding="utf-8", xml_declaration=True) + b"\n"
    try:
        if target == "stdout":
            sys.stdout.flush()
            sys.stdout.buffer.write(data)
            sys.stdout.flush()
        elif target == "stream":
            with open(os.open(path, os.O_WRONLY | os.O_CLOEXEC), "wb") as stream:
                stream.write(data)
        else:
            write_atomic(Path(path), data)
    except OSError as error:
        raise OutputError(f"{path}: cannot write the JUnit XML: {error.strerror or error}") from None


# -- a plain assertion, for hand-written tests ----------------------------------------------

def assert_bounds(recording: Recording | str | Path, bounds: Mapping[str, object]) -> list[Check]:
    """Assert that one run keeps its bounds: ``bounds`` maps a residual (or "*", or
    a reference error, such as "tension_error") to its max (a number or an expression of rtol, atol and T) or to a
    table of limits ({"max": "50 * rtol", "growth_max": 1.2}). Raises AssertionError
    listing every limit exceeded; returns the checks."""
    if not isinstance(recording, Recording):
        recording = load(recording)
    rows = [{"model": ANY, "residual": residual, **(limits if isinstance(limits, Mapping) else {"max": limits})}
            for residual, limits in bounds.items()]
    checks = check([recording], [parse_bound(row, "assert_bounds", number) for number, row in enumerate(rows, 1)])
    exceeded = [check.describe() for check in checks if not check.holds]
    if exceeded:
        raise AssertionError("\n".join(exceeded))
    return checks
