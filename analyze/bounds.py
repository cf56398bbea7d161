"""Residual bounds as a file: which runs must keep which residual below what, checked
against their recordings (``analyze check``, the pytest plugin, ``analyze.assert_bounds``).

A bounds file is TOML, a list of ``[[bound]]`` tables (docs/bounds.md)::

    [[bound]]
    model = "pendulum"              # or "*"
    formulation = "projection"      # optional, as are method, backend and rtol
    residual = "position_residual"  # or "*" (every residual of the run), or "reaction_error"
    max = "1e-12"                   # a number, or an expression of rtol, atol and T
    growth_max = 1.2                # optional: the growth law's exponent at most this

    >>> import analyze
    >>> bounds = analyze.load_bounds("tests/bounds.toml")
    >>> checks = analyze.check(analyze.load_each(["recordings/"]), bounds)
    >>> [c.describe() for c in checks if not c.holds]
    >>> analyze.assert_bounds("run.mcap", {"position_residual": "50 * rtol"})

What is checked is what ``analyze.measure`` finds in a run: per residual max |r|, the
final r and the growth law of its envelope (exponent p); and the reaction error against
a reference solution where one applies. The expressions go through the project's safe
evaluator (``analyze.expressions``): a bounds file is data, never code.
"""

from __future__ import annotations

import math
import tomllib
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from analyze.drift import Drift, measure
from analyze.expressions import Expression, ExpressionError, parse
from analyze.recordings import Recording, load
from analyze.report import OutputError, _write_atomic

SELECTORS = ("model", "formulation", "method", "backend")  # each: a value of the run record, or "*"
SIZE_LIMITS = ("max", "final", "reaches")  # numbers, or expressions of EXPRESSION_NAMES
EXPONENT_LIMITS = ("growth_max", "growth_min")  # numbers: the growth law's exponent p
KEYS = (*SELECTORS, "rtol", "residual", *SIZE_LIMITS, *EXPONENT_LIMITS, "expect", "why")
EXPRESSION_NAMES = {"rtol": "rtol", "atol": "atol", "T": "duration"}  # name -> the run record's entry
REACTION_ERROR = "reaction_error"  # max / final |reaction - reference|, where a reference applies
ANY = "*"
STATUS = "status"  # the residual name of the check that a run finished as expected


class BoundsError(ValueError):
    """A bounds file, or a bound, that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class Bound:
    """One ``[[bound]]`` table: which runs (the selectors), which residual, which limits."""

    where: str  # "tests/bounds.toml: bound[3]", for messages
    select: tuple[tuple[str, str], ...]  # (selector, required value); absent selectors match any run
    rtols: tuple[float, ...] | None  # only runs at these tolerances; None: any
    residual: str  # a residual's name, ANY, or REACTION_ERROR
    sizes: tuple[tuple[str, Expression], ...]  # (one of SIZE_LIMITS, its expression)
    exponents: tuple[tuple[str, float], ...]  # (one of EXPONENT_LIMITS, its value)
    expect: str  # "ok"; or "failed" for a run that must fail (nothing measured then)
    why: str

    def applies_to(self, recording: Recording) -> bool:
        described = _described(recording)
        if any(described[key] != value for key, value in self.select):
            return False
        if self.rtols is None:
            return True
        rtol = _number(recording.metadata.get("rtol"))
        return rtol is not None and any(math.isclose(rtol, r, rel_tol=1e-9) for r in self.rtols)

    @property
    def label(self) -> str:
        """The selectors and the residual, as a test name's words: pendulum-acceleration-position_residual."""
        return "-".join([*(value for _, value in self.select),
                         "expect-failed" if self.expect == "failed" else self.residual.replace(ANY, "all-residuals")])


def _described(recording: Recording) -> dict[str, str]:
    return {"model": recording.model, "formulation": recording.formulation,
            "method": recording.metadata.get("method", ""), "backend": recording.metadata.get("backend", "")}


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
    unknown = sorted(set(table) - {"bound"})
    if unknown:
        raise BoundsError(f"{path}: unknown key {unknown[0]!r} (a bounds file holds [[bound]] tables)")
    rows = table.get("bound")
    if not isinstance(rows, list) or not rows:
        raise BoundsError(f"{path}: no [[bound]] tables")
    return [parse_bound(row, f"{path}: bound[{number}]") for number, row in enumerate(rows, start=1)]


def parse_bound(row: Mapping, where: str) -> Bound:
    """One bound from its table (as TOML gives it); ``where`` names it in error messages."""
    if not isinstance(row, Mapping):
        raise BoundsError(f"{where}: is not a table")
    unknown = sorted(set(row) - set(KEYS))
    if unknown:
        raise BoundsError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(KEYS)})")
    for key in (*SELECTORS, "residual", "expect", "why"):
        if key in row and not (isinstance(row[key], str) and row[key]):
            raise BoundsError(f"{where}.{key}: must be a non-empty string, got {row[key]!r}")
    if "model" not in row:
        raise BoundsError(f"{where}: no 'model' (a model's name, or \"*\" for any)")
    expect = row.get("expect", "ok")
    if expect not in ("ok", "failed"):
        raise BoundsError(f"{where}.expect: must be \"ok\" or \"failed\", got {expect!r}")
    sizes = tuple((key, _size_limit(row[key], f"{where}.{key}")) for key in SIZE_LIMITS if key in row)
    exponents = tuple((key, _exponent(row[key], f"{where}.{key}")) for key in EXPONENT_LIMITS if key in row)
    residual = row.get("residual")
    _check_limits(where, expect, residual, sizes, exponents)
    return Bound(where=where, select=tuple((key, row[key]) for key in SELECTORS if row.get(key, ANY) != ANY),
                 rtols=_rtols(row["rtol"], f"{where}.rtol") if "rtol" in row else None,
                 residual=residual or ANY, sizes=sizes, exponents=exponents, expect=expect, why=row.get("why", ""))


def _check_limits(where: str, expect: str, residual: str | None, sizes: tuple, exponents: tuple) -> None:
    """A bound says something, and only what can be measured."""
    if expect == "failed":
        if residual or sizes or exponents:
            raise BoundsError(f"{where}: expect = \"failed\" takes no residual or limit (a failed run is not measured)")
        return
    if residual is None:
        raise BoundsError(f"{where}: no 'residual' (a residual's name, \"*\", or {REACTION_ERROR!r})")
    if not sizes and not exponents:
        raise BoundsError(f"{where}: no limit (one of {', '.join(SIZE_LIMITS + EXPONENT_LIMITS)})")
    if residual == REACTION_ERROR and exponents:
        raise BoundsError(f"{where}.{exponents[0][0]}: the reaction error has no growth law (only max and final)")


def _size_limit(value, where: str) -> Expression:
    """A number, or an expression of ``EXPRESSION_NAMES``; a constant one is checked now."""
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise BoundsError(f"{where}: must be a number or an expression string, got {value!r}")
    try:
        expression = parse(repr(float(value)) if not isinstance(value, str) else value, names=EXPRESSION_NAMES)
    except ExpressionError as error:
        raise BoundsError(f"{where}: {error}") from None
    if not expression.names:
        _limit_value(expression, {}, where)
    return expression


def _limit_value(expression: Expression, values: Mapping[str, float], where: str) -> float:
    value = float(expression.evaluate(values))
    if not (math.isfinite(value) and value >= 0):
        shown = ", ".join(f"{k} = {v:g}" for k, v in values.items())
        raise BoundsError(f"{where}: {expression.text!r} is {value:g}{f' at {shown}' if shown else ''}"
                          f" (a bound must be a finite number >= 0)")
    return value


def _exponent(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise BoundsError(f"{where}: must be a finite number (an exponent of t), got {value!r}")
    return float(value)


def _rtols(value, where: str) -> tuple[float, ...]:
    values = value if isinstance(value, list) else [value]
    if not values or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0 for v in values):
        raise BoundsError(f"{where}: must be a tolerance or a list of them (numbers > 0), got {value!r}")
    return tuple(float(v) for v in values)


# -- checking recordings against bounds -----------------------------------------------------

@dataclass(frozen=True)
class Check:
    """One limit of one bound on one residual of one run, and whether the run kept it."""

    path: Path  # the recording
    bound: Bound
    residual: str  # the residual, REACTION_ERROR, or STATUS
    quantity: str  # one of SIZE_LIMITS or EXPONENT_LIMITS, or STATUS
    expression: str  # the limit as written ("50 * rtol"; "ok" / "failed" for the status)
    limit: float | str  # its value for this run
    measured: float | str | None  # None: not measurable (no samples, no growth law fitted)
    holds: bool

    @property
    def margin(self) -> float | None:
        """How far inside its limit the run stayed: for max and final the factor
        limit / measured (2: half the bound used), for reaches measured / limit, for
        the growth exponents the difference in p (>= 0 holds). Below 1 (factors) or 0
        (exponents) the limit is exceeded; None for the status and what was not measured."""
        if self.quantity == STATUS or self.measured is None:
            return None
        if self.quantity in EXPONENT_LIMITS:
            return self.limit - self.measured if self.quantity == "growth_max" else self.measured - self.limit
        small, large = (self.measured, self.limit) if self.quantity != "reaches" else (self.limit, self.measured)
        return math.inf if small == 0 else large / small

    def describe(self) -> str:
        """One line: what was measured against what, and whether it holds."""
        name = self.path.name
        if self.quantity == STATUS:
            return (f"{name}: status {self.measured!r}, expected {self.limit!r} ({self.bound.where})"
                    if not self.holds else f"{name}: status {self.measured!r} as expected ({self.bound.where})")
        if self.measured is None:
            return f"{name}: {self.residual} {self.quantity}: not measurable ({self.bound.where})"
        relation = {"max": "|max|", "final": "|final|", "reaches": "max", "growth_max": "growth p",
                    "growth_min": "growth p"}[self.quantity]
        below = self.quantity in ("max", "final", "growth_max")
        sign = ("<=" if self.holds else ">") if below else (">=" if self.holds else "<")
        plain = self.quantity in EXPONENT_LIMITS or _number(self.expression) is not None
        limit = f"{self.limit:.3g}" if plain else f"{self.expression} = {self.limit:.3g}"
        return f"{name}: {self.residual} {relation} {self.measured:.3g} {sign} {limit} ({self.bound.where})"

    def as_dict(self) -> dict:
        margin = self.margin
        return {"file": str(self.path), "bound": self.bound.where, "residual": self.residual,
                "quantity": self.quantity, "expression": self.expression, "limit": self.limit,
                "measured": self.measured, "margin": None if margin is None or not math.isfinite(margin) else margin,
                "holds": self.holds}


def check(recordings: Iterable[Recording], bounds: list[Bound]) -> list[Check]:
    """Every recording against every bound that applies to it, one run in memory at a
    time (``load_each``). ``BoundsError`` for a bound whose residual none of the runs it
    applies to has (a typo, most likely), or a limit that cannot be evaluated for a run."""
    checks: list[Check] = []
    found: dict[str, set[str]] = {}  # per bound that applied to some run: the residuals those runs have
    for recording in recordings:
        applicable = [bound for bound in bounds if bound.applies_to(recording)]
        if not applicable:
            continue
        drift = measure(recording)
        for bound in applicable:
            found.setdefault(bound.where, set()).update(_measured_names(drift))
        checks.extend(check_run(recording, applicable, drift))
        del recording, drift  # before the next file is read
    for bound in bounds:
        names = found.get(bound.where)
        if names is not None and bound.expect == "ok" and bound.residual != ANY and bound.residual not in names:
            raise BoundsError(f"{bound.where}.residual: no recording it applies to has {bound.residual!r}"
                              f" (they have: {', '.join(sorted(names)) or 'none'})")
    return checks


def check_run(recording: Recording, bounds: list[Bound], drift: Drift | None = None) -> list[Check]:
    """One run against ``bounds`` (those that do not apply to it are skipped); ``drift``:
    its ``measure``, if already taken."""
    applicable = [bound for bound in bounds if bound.applies_to(recording)]
    if not applicable:
        return []
    drift = drift or measure(recording)
    return [check for bound in applicable for check in _bound_checks(recording, bound, drift)]


def _measured_names(drift: Drift) -> set[str]:
    return set(drift.residuals) | ({REACTION_ERROR} if drift.tension_error is not None else set())


def _bound_checks(recording: Recording, bound: Bound, drift: Drift) -> list[Check]:
    if bound.expect == "failed" or recording.status != "ok":  # a run that did not finish has nothing to measure
        status = recording.status or "unknown"
        return [Check(recording.path, bound, STATUS, STATUS, bound.expect, bound.expect,
                      status if status == "ok" or not recording.reason else f"{status}: {recording.reason}",
                      holds=status == bound.expect)]
    names = list(drift.residuals) if bound.residual == ANY else [bound.residual]
    checks = []
    for name in names:
        measured = drift.tension_error if name == REACTION_ERROR else drift.residuals.get(name)
        if measured is None:  # not this run's (another run the bound applies to has it)
            continue
        for quantity, expression in bound.sizes:
            limit = _limit_value(expression, _expression_values(recording, expression, f"{bound.where}.{quantity}"),
                                 f"{recording.path}: {bound.where}.{quantity}")
            value = measured["final" if quantity == "final" else "max"]
            value = None if value is None or not math.isfinite(value) else abs(value)
            holds = value is not None and (value >= limit if quantity == "reaches" else value <= limit)
            checks.append(Check(recording.path, bound, name, quantity, expression.text, limit, value, holds))
        for quantity, limit in bound.exponents:
            law = measured["growth"]
            p = law.p if law is not None and math.isfinite(law.p) else None
            holds = p is not None and (p <= limit if quantity == "growth_max" else p >= limit)
            checks.append(Check(recording.path, bound, name, quantity, repr(limit), limit, p, holds))
    return checks


def _expression_values(recording: Recording, expression: Expression, where: str) -> dict[str, float]:
    """rtol, atol and T (the run's duration) as the run record gives them, those the expression uses."""
    values = {}
    for name in sorted(expression.names):
        value = _number(recording.metadata.get(EXPRESSION_NAMES[name]))
        if value is None:
            raise BoundsError(f"{recording.path}: {where} uses {name}, and the recording gives no"
                              f" {EXPRESSION_NAMES[name]!r}")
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
    return f"{margin:+.2f}" if check.quantity in EXPONENT_LIMITS else f"x{margin:.3g}"


def checks_table(checks: list[Check]) -> str:
    """One row per check: file, bound, residual, limit, measured, margin, and whether it holds."""
    if not checks:
        return "no bound applies to any of the recordings"
    rows = [{"file": check.path.name, "bound": check.bound.where.rpartition(": ")[2], "residual": check.residual,
             "quantity": check.quantity, "limit": _shown(check.limit),
             "expression": check.expression if _number(check.expression) is None else "",
             "measured": _shown(check.measured), "margin": _shown_margin(check),
             "result": "holds" if check.holds else "EXCEEDED"} for check in checks]
    return pd.DataFrame(rows).to_string(index=False)


def write_junit_xml(checks: list[Check], path: str | Path) -> None:
    """The checks as a JUnit XML test suite (one test case per check), written atomically."""
    path = Path(path)
    suite = ET.Element("testsuite", name="analyze check", tests=str(len(checks)),
                       failures=str(sum(not check.holds for check in checks)), errors="0", skipped="0")
    for check in checks:
        case = ET.SubElement(suite, "testcase", classname=check.path.name,
                             name=f"{check.bound.where.rpartition(': ')[2]} {check.residual} {check.quantity}")
        if not check.holds:
            ET.SubElement(case, "failure", message=check.describe()).text = check.describe()
    document = ET.Element("testsuites")
    document.append(suite)
    try:
        _write_atomic(path, ET.tostring(document, encoding="utf-8", xml_declaration=True))
    except OSError as error:
        raise OutputError(f"{path}: cannot write the JUnit XML: {error.strerror or error}") from None


# -- a plain assertion, for hand-written tests ----------------------------------------------

def assert_bounds(recording: Recording | str | Path, bounds: Mapping[str, object]) -> list[Check]:
    """Assert that one run keeps its bounds: ``bounds`` maps a residual (or "*", or
    "reaction_error") to its max (a number or an expression of rtol, atol and T) or to a
    table of limits ({"max": "50 * rtol", "growth_max": 1.2}). Raises AssertionError
    listing every limit exceeded; returns the checks."""
    if not isinstance(recording, Recording):
        recording = load(recording)
    rows = [{"model": ANY, "residual": residual, **(limits if isinstance(limits, Mapping) else {"max": limits})}
            for residual, limits in bounds.items()]
    checks = check([recording], [parse_bound(row, f"assert_bounds[{row['residual']!r}]") for row in rows])
    exceeded = [check.describe() for check in checks if not check.holds]
    if exceeded:
        raise AssertionError("\n".join(exceeded))
    return checks
