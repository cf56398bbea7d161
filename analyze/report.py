"""``analyze report``: one HTML page (images embedded, readable offline), the same in
Markdown (with PNG files beside it) and summary.json (``run_summary`` of every run).

    >>> import analyze
    >>> analyze.write_report(analyze.load_each(["recordings/"]), "report/")
    {'html': PosixPath('report/report.html'), 'markdown': ..., 'json': ...}
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import re
import tempfile
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from dataclasses import dataclass, replace
from functools import partial
from statistics import median

from analyze import comparison, figures
from analyze.drift import AGREEMENT, ROUND_OFF, SAME_TIME, horizons, measure
from analyze.output import OutputError, write_atomic
from analyze.recordings import NoReadableRecording, Recording
from analyze.sections import assign_sections, section_of, versions_note
from analyze.summary import error_label, growth_text, one_at_a_time, run_summary, setting_label, settings
from analyze.text import count, progress_bar, shorten

LOST = 1e-2  # above this at every tolerance a residual is "lost"
GOOD_FIT = 0.8  # R^2 from which a growth exponent is read as a law
DRIFT_P = 0.3  # an envelope growing faster than t^0.3 drifts; slower is bounded
AT_TOLERANCE = 10  # a residual that stays below 10 x rtol is held "within the tolerance"
BASELINE = "acceleration"  # the formulation whose cost the others are compared with
REPRESENTATIVE_RTOL = 1e-6  # the drift-in-time figures show each row's run at the rtol closest to this
LONG_HORIZON = 100.0  # from two decades of horizons (10 and 100 s) on, a model's runs are compared by horizon


def _g(value, digits=3) -> str:
    """A measured value with ``digits`` significant digits; from 10^digits to 10^6 as the
    whole number (103, not 1e+02)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if 10 ** digits <= abs(value) < 1e6:
        return f"{value:.0f}"
    return f"{value:.{digits}g}"


def _unit(entries: list[dict], name: str) -> str:
    """The unit the runs' descriptions record for ``name`` ('' where none does), as printed."""
    return figures.unit_text(next((e.get("units", {}).get(name) for e in entries if e.get("units", {}).get(name)), ""))


def _units_of(entries: list[dict]) -> dict[str, str]:
    """Every unit the runs' descriptions record, by name."""
    return {name: unit for e in entries for name, unit in e.get("units", {}).items() if unit}


def _with_unit(text: str, unit: str) -> str:
    return f"{text} {unit}" if unit and text not in ("–", "") else text


def _header(text: str, unit: str) -> str:
    """A table header with its unit: 'max |position_residual| [m²]'."""
    return f"{text} [{unit}]" if unit else text


# -- which runs go together: nothing is merged ------------------------------------------------

FORMULATION_KEYS = ("formulation",)  # with every option.*: what makes a formulation variant


@dataclass(frozen=True)
class Grouping:
    """One model's runs as a table: a column per rtol, a row per combination of every other
    setting that differs among the runs (each labelled with what differs), so that each run
    has a cell of its own. A setting that follows the rtol (the study's atol) goes with the
    column; runs whose settings are all the same (two copies of one run) get a row each."""

    model: str
    common: dict[str, str]  # the settings every run shares
    columns: list[tuple[float | None, str]]  # (rtol, header)
    rows: dict[str, dict]  # label -> {"entries": [...], "key": {setting: value}}
    label_of: dict[str, str]  # entry path -> its row's label
    implied: list[str]  # settings that differ, but only with the others (ggl's method, v0's initial speed)

    def cell(self, label: str, rtol) -> dict | None:
        return next((e for e in self.rows[label]["entries"] if e["rtol"] == rtol), None)


def group(entries: list[dict], model: str) -> Grouping:
    """The ``Grouping`` of one section's runs (``model``: the section, ``analyze.sections``)."""
    ours = [e for e in entries if section_of(e) == model]
    every = [settings(e) | _description_setting(e, ours) for e in ours]
    keys = list(dict.fromkeys(k for s in every for k in s if k != "model" or _mixed(ours)))
    differing = [k for k in keys if len({s.get(k, "") for s in every}) > 1]
    # an option tells runs apart only among runs of its formulation (the others do not have it)
    differing = [k for k in differing if not k.startswith("option.") or any(
        len({s.get(k, "") for s in every if s["formulation"] == f}) > 1 for f in {s["formulation"] for s in every})]
    follows_rtol = [k for k in differing if k != "rtol" and "rtol" in differing and all(
        len({s.get(k, "") for s in every if s["rtol"] == r}) == 1 for r in {s["rtol"] for s in every})]
    row_keys = [k for k in differing if k != "rtol" and k not in follows_rtol]
    row_keys, implied = _drop_implied(row_keys, every)
    rtols = sorted({e["rtol"] for e in ours}, key=lambda r: -(r if r is not None else -1))
    columns = []
    for rtol in rtols:
        with_rtol = [s for e, s in zip(ours, every) if e["rtol"] == rtol]
        extra = ", ".join(f"{setting_label(k)} {with_rtol[0][k]}" for k in follows_rtol if with_rtol[0].get(k, ""))
        title = f"fixed step (no rtol{f'; {extra}' if extra else ''})" if rtol is None else \
            f"rtol {rtol:g}" + (f" ({extra})" if extra else "")
        columns.append((rtol, title))
    keyed = [{k: s.get(k, "") for k in row_keys} for s in every]
    seen = [(tuple(key.items()), e["rtol"]) for key, e in zip(keyed, ours)]
    for key, place, e in zip(keyed, seen, ours):
        if seen.count(place) > 1:  # the same settings twice: the file tells them apart
            key["file"] = e["file"]
    rows: dict[str, dict] = {}
    label_of = {}
    for key, e in zip(keyed, ours):
        label = row_label(e, key)
        rows.setdefault(label, {"entries": [], "key": key})["entries"].append(e)
        label_of[e["path"]] = label
    common = {k: every[0][k] for k in keys if all(s.get(k) == every[0].get(k) for s in every)}
    return Grouping(model, common, columns, rows, label_of, implied)


def _mixed(ours: list[dict]) -> bool:
    """A section of several models (one mechanism): the model is a setting that tells runs apart."""
    return len({e["model"] for e in ours}) > 1


def _description_setting(entry: dict, ours: list[dict]) -> dict[str, str]:
    """In a section of several descriptions of one model name (a mechanism declared by two
    versions of a file), the description's digest is a setting that tells runs apart."""
    same_name = {e.get("description", "") for e in ours if e["model"] == entry["model"]}
    return {"description": entry.get("description", "")} if len(same_name) > 1 else {}


def _drop_implied(keys: list[str], every: list[dict[str, str]]) -> tuple[list[str], list[str]]:
    """``keys`` without those the others decide (ggl's method is IDA; the initial speed is the
    parameter v0): they tell no two runs apart that the others do not. The formulation
    stays; an initial state goes before a parameter, a parameter before the rest."""
    order = sorted(keys, key=lambda k: (not _formulation_key(k), k.startswith("initial."), not k.startswith("parameter.")))
    kept, implied = list(order), []
    for key in reversed(order):
        others = [k for k in kept if k != key]
        if _formulation_key(key):
            continue
        groups: dict[tuple, set] = {}
        for s in every:
            groups.setdefault(tuple(s.get(k, "") for k in others), set()).add(s.get(key, ""))
        if all(len(values) == 1 for values in groups.values()):
            kept.remove(key)
            implied.append(key)
    return [k for k in keys if k in kept], [k for k in keys if k in implied]


def _formulation_key(key: str) -> bool:
    return key in FORMULATION_KEYS or key.startswith("option.")


def row_label(entry: dict, key: dict[str, str]) -> str:
    """The formulation (with the options that tell its runs apart), then every other setting
    that differs: 'baumgarte (omega=5)', 'projection, v0=4'."""
    options = [f"{setting_label(k)}={v}" for k, v in key.items() if k.startswith("option.") and k != "option.on_singular"
               and v != ""]
    label = figures.variant(entry)
    if options:
        label = f"{label} ({', '.join(options)})" if "(" not in label else f"{label[:-1]}, {', '.join(options)})"
    rest = [f"{setting_label(k)}={v}" for k, v in key.items() if not _formulation_key(k)]
    return ", ".join([label, *rest])


def _setting_unit(key: str, units: dict[str, str]) -> str:
    """A setting's unit: seconds for the horizon and the sample step, a parameter's or a
    state's from the description."""
    kind, _, name = key.partition(".")
    if key in ("duration", "sample_dt"):
        return "s"
    return figures.unit_text(units.get(name, "")) if kind in ("parameter", "initial") else ""


def _settings_sentence(grouping: Grouping, count: int, units: dict[str, str] | None = None) -> str:
    shown = {k: v for k, v in grouping.common.items() if v != "" and k not in FORMULATION_KEYS}
    def with_unit(key: str, value: str) -> str:  # 'solver steps' is no number: no unit
        unit = _setting_unit(key, units or {})
        return f"{value} {unit}" if unit and re.match(r"[-+.\d]", value) else value
    common = ", ".join(f"{setting_label(k)} {with_unit(k, v)}" for k, v in shown.items())
    differing = sorted({setting_label(k) for row in grouping.rows.values() for k in row["key"]})
    implied = f" (which decide {', '.join(map(setting_label, grouping.implied))})" if grouping.implied else ""
    plural = lambda n, what: f"{n} {what}" + ("s" if n != 1 else "")  # noqa: E731
    return (f"{plural(count, 'run')} in {plural(len(grouping.rows), 'row')}"
            + (f", which differ in {', '.join(differing)}{implied}" if differing else "")
            + (f"; all with {common}" if common else "") + ".")


# -- what the numbers say, in words ---------------------------------------------------------

def _span(values: list[float], fmt) -> str:
    """'a to b', or one value when they read the same."""
    low, high = fmt(min(values)), fmt(max(values))
    return low if low == high else f"{low} to {high}"


def _verdict(runs: list[dict], name: str) -> str:
    unit = _unit(runs, name)
    value = lambda v: _with_unit(_g(v, 2), unit)  # noqa: E731
    maxima = [e["residuals"][name]["max"] for e in runs if e["residuals"].get(name, {}).get("max") is not None]
    if not maxima:
        return f"`{name}`: no samples"
    if max(maxima) < ROUND_OFF:
        return f"keeps `{name}` to round-off (max {value(max(maxima))})"
    if min(maxima) > LOST:
        return f"loses `{name}` at every tolerance (max {_span(maxima, value)})"
    laws = [e["residuals"][name]["growth"] for e in runs
            if e["residuals"][name]["growth"] and e["residuals"][name]["max"] >= ROUND_OFF]
    fitted = [g for g in laws if g["r2"] >= GOOD_FIT]
    relative = [e["residuals"][name]["max"] / e["rtol"] for e in runs if _tolerance(e)]
    per_rtol = max(relative) if relative else None  # None: no run says which tolerance it kept
    if fitted and median(g["p"] for g in fitted) > DRIFT_P:
        law = (f"t^p, p = {_span([g['p'] for g in fitted], lambda v: f'{v:.2f}')} "
               f"(R² ≥ {min(g['r2'] for g in fitted):.2f})")
        if per_rtol is None:
            return f"lets `{name}` drift as {law}, up to {value(max(maxima))} by the end"
        if per_rtol <= AT_TOLERANCE:
            return f"holds `{name}` within {_g(per_rtol, 2)} × rtol, though its envelope still grows as {law}"
        return f"lets `{name}` drift as {law}, up to {_g(per_rtol, 3)} × rtol by the end"
    if per_rtol is None:
        return f"keeps `{name}` bounded (max {value(max(maxima))})"
    return f"keeps `{name}` bounded, at the tolerance's level (max {_g(per_rtol, 2)} × rtol)"


def _tolerance(entry: dict) -> bool:
    """Whether the run recorded a usable rtol (a crafted one may say -1 or nothing)."""
    return entry["rtol"] is not None and entry["rtol"] > 0


def _baseline(grouping: Grouping, label: str) -> dict[float, int]:
    """nfev by rtol of the ``BASELINE`` formulation's row with the same other settings."""
    rest = {k: v for k, v in grouping.rows[label]["key"].items() if not _formulation_key(k)}
    for row in grouping.rows.values():
        first = row["entries"][0]
        same = {k: v for k, v in row["key"].items() if not _formulation_key(k)}
        if first["formulation"] == BASELINE and same == rest:
            return {e["rtol"]: e["cost"]["nfev"] for e in row["entries"] if e["status"] == "ok" and e["cost"]["nfev"]}
    return {}


def _cost(ok: list[dict], baseline: dict[float, int], is_baseline: bool) -> str:
    ratios = [e["cost"]["nfev"] / baseline[e["rtol"]] for e in ok if e["rtol"] in baseline and e["cost"]["nfev"]]
    if ratios and not is_baseline:
        over = f" (median over {len(ratios)} tolerances)" if len(ratios) > 1 else ""
        return f"; it costs {_g(median(ratios), 2)}× the function evaluations of `{BASELINE}` at the same rtol{over}"
    counts = [e["cost"]["nfev"] for e in ok if e["cost"]["nfev"]]
    if not counts:
        return ""
    over = " over the tolerances" if len(counts) > 1 else ""
    return f"; {_span(counts, count)} function evaluations{over}"


def conclusions(entries: list[dict]) -> list[str]:
    """One sentence per model and row (a formulation and what else tells its runs apart):
    which constraint it keeps, at what cost."""
    lines = []
    for model in dict.fromkeys(map(section_of, entries)):
        grouping = group(entries, model)
        for label, row in grouping.rows.items():
            runs = row["entries"]
            ok = [e for e in runs if e["status"] == "ok" and e["samples"]]
            if not ok:
                lines.append(f"**{md_text(model)}, {md_text(label)}** fails at once"
                             + (" (its reason: below)." if runs[0]["reason"] else ", with no reason recorded."))
                continue
            names = [name for name in ok[0]["residuals"] if all(name in e["residuals"] for e in ok)]
            verdicts = "; ".join(_verdict(ok, name) for name in names)
            cost = _cost(ok, _baseline(grouping, label), runs[0]["formulation"] == BASELINE)
            lines.append(f"**{md_text(model)}, {md_text(label)}** {verdicts}{cost}.")
    return lines


def failures(entries: list[dict]) -> list[str]:
    """Every run that did not finish, in its own words; and what the runs that carried on
    past a singularity (on_singular=lstsq) made of it."""
    lines = [f"**{md_text(e['model'])}** ({md_text(e['file'])}, {md_text(figures.variant(e))}) stopped "
             f"({md_text(e['status'])}): {md_text(e['reason'] or 'no reason recorded')}"
             for e in entries if e["status"] not in ("ok", "")]
    for model in dict.fromkeys(map(section_of, entries)):
        carried = [e for e in entries if section_of(e) == model and e["options"].get("on_singular") == "lstsq"
                   and e["status"] == "ok" and e["diagnosis"]]
        if carried:
            worst = {name: max(e["residuals"][name]["max"] or 0 for e in carried) for name in carried[0]["residuals"]
                     if name not in carried[0]["invariants"]}
            stopped = {e["reason"] for e in entries if section_of(e) == model and e["status"] == "failed"}
            said = ("the same diagnosis" if any(carried[0]["diagnosis"] in r for r in stopped)
                    else f"the diagnosis '{md_text(carried[0]['diagnosis'])}'")
            lines.append(f"**{md_text(model)}, on_singular=lstsq** ({len(carried)} runs) carried on past {said}, "
                         "as MATLAB/Octave do; the least-squares solution then "
                         f"violates the constraints whatever the tolerance: "
                         + ", ".join(f"max |{md_text(n)}| = {_with_unit(_g(v), _unit(carried, n))}"
                                     for n, v in worst.items()) + ".")
    return lines


# -- the verdict: the report at a glance ------------------------------------------------------

VERDICT_REASON = 90  # characters of a failure's reason in the verdict table (in full below it)


def _row_max(runs: list[dict], name: str) -> float | None:
    """The largest max |name| over a row's finished runs (its worst tolerance), None without one."""
    values = [e["residuals"][name]["max"] for e in runs if e["status"] == "ok" and e["samples"]
              and e["residuals"].get(name, {}).get("max") is not None]
    return max(values) if values else None


def _row_cost(grouping: Grouping, label: str) -> str:
    """A row's cost in a few words: its median nfev ratio to BASELINE at the same rtol, else its counts."""
    runs = grouping.rows[label]["entries"]
    ok = [e for e in runs if e["status"] == "ok" and e["cost"]["nfev"]]
    baseline = _baseline(grouping, label)
    ratios = [e["cost"]["nfev"] / baseline[e["rtol"]] for e in ok if e["rtol"] in baseline]
    if ratios and runs[0]["formulation"] != BASELINE:
        return f"{_g(median(ratios), 2)}× {BASELINE}'s function evaluations"
    counts = [e["cost"]["nfev"] for e in ok]
    return f"{_span(counts, count)} function evaluations" if counts else "–"


def verdict(entries: list[dict]) -> tuple[list[str], list[list[str]]]:
    """The report at a glance: per model and drift measure, which row keeps it best (the
    smallest max over its tolerances; every row at round-off where the best is), that max
    with its unit, its cost, and which rows lose it (above LOST at every tolerance) or met a
    singularity; per model, a last row for the rows whose runs failed, with the reason."""
    header = ["model", "constraint or conserved quantity", "kept best by", "its max |r| (worst tolerance)",
              "at what cost", "lost by, and why"]
    rows = []
    for model in dict.fromkeys(map(section_of, entries)):
        grouping = group(entries, model)
        ours = [e for e in entries if section_of(e) == model]
        names = list(dict.fromkeys(name for e in ours for name in e["residuals"]))
        for name in names:
            unit = _unit(ours, name)
            maxima = {label: _row_max(row["entries"], name) for label, row in grouping.rows.items()}
            sound = {label: v for label, v in maxima.items() if v is not None and math.isfinite(v)
                     and not any(e["diagnosis"] for e in grouping.rows[label]["entries"] if e["status"] == "ok")}
            if not sound:
                rows.append([model, _header(name, unit), "no run kept it", "–", "–", ""])
                continue
            least = min(sound.values())
            best = [label for label, v in sound.items() if v < ROUND_OFF] if least < ROUND_OFF else \
                [min(sound, key=sound.get)]
            top = max(sound[label] for label in best)
            value = f"≤ {_with_unit(_g(top, 2), unit)} (round-off)" if top < ROUND_OFF else _with_unit(_g(top, 2), unit)
            costs = "; ".join((f"{label}: " if len(best) > 1 else "") + _row_cost(grouping, label) for label in best)
            lost = []
            for label, v in maxima.items():
                runs = grouping.rows[label]["entries"]
                ok = [e for e in runs if e["status"] == "ok" and e["samples"]]
                smallest = min((e["residuals"][name]["max"] for e in ok if e["residuals"].get(name, {}).get("max")
                                is not None), default=None)
                if smallest is not None and smallest > LOST and label not in best:
                    past = any(e["diagnosis"] for e in ok)
                    lost.append(f"{label} (max {_with_unit(_g(v, 2), unit)}" + (", past a singularity" if past else "")
                                + ")")
            rows.append([model, _header(name, unit), ", ".join(best), value, costs, "; ".join(lost) or "none"])
        failed = []
        for label, row in grouping.rows.items():
            stopped = [e for e in row["entries"] if e["status"] not in ("ok", "")]
            if stopped:
                where = ("every run" if len(stopped) == len(row["entries"]) else
                         f"{len(stopped)} of {len(row['entries'])} runs")
                reason = stopped[0]["reason"] or "no reason recorded"
                failed.append(f"{label}: {where} {stopped[0]['status']}: {shorten(reason, VERDICT_REASON)}")
        carried = [e for e in ours if e["status"] == "ok" and e["diagnosis"]]
        if carried:
            failed.append(f"{grouping.label_of[carried[0]['path']]}: carried on past "
                          f"{shorten(carried[0]['diagnosis'], VERDICT_REASON)}")
        if failed:
            rows.append([model, "(the runs themselves)", "–", "–", "–", "; ".join(failed)])
    for i in range(len(rows) - 1, 0, -1):  # each model named once, on its first row
        if rows[i][0] == rows[i - 1][0]:
            rows[i][0] = ""
    return header, rows


# -- tables -----------------------------------------------------------------------------------

def pivot(grouping: Grouping, cell) -> tuple[list[str], list[list[str]]]:
    """Rows as ``grouping`` labels them, a column per rtol, cells ``cell(entry)``."""
    header = ["run"] + [title for _, title in grouping.columns]
    rows = []
    for label in grouping.rows:
        found = [grouping.cell(label, rtol) for rtol, _ in grouping.columns]
        rows.append([label] + ["" if e is None else cell(e) for e in found])
    return header, rows


def _residual_cell(name):
    def cell(e):
        res = e["residuals"].get(name)
        return e["status"] if e["status"] != "ok" else _g(res["max"] if res else None, 2)
    return cell


def _growth_cell(name):
    def cell(e):
        res = e["residuals"].get(name)
        text = growth_text(res) if res else "-"
        return "–" if text == "-" else text
    return cell


def model_tables(entries: list[dict], grouping: Grouping) -> list[tuple[str, list[str], list[list[str]]]]:
    ours = [e for e in entries if section_of(e) == grouping.model]
    names = list(dict.fromkeys(name for e in ours for name in e["residuals"]))
    tables = [(_header(f"max |{name}|", _unit(ours, name)), *pivot(grouping, _residual_cell(name))) for name in names]
    tables += [(f"growth exponent p of |{name}|'s envelope ~ t^p [95% CI], R²",
                *pivot(grouping, _growth_cell(name))) for name in names]
    tables.append(("function evaluations (steps), counts", *pivot(grouping, lambda e: (
        f"{count(e['cost']['nfev'])} ({count(e['cost']['steps'])})"))))
    if any(e["cost"]["wall_time_s"] for e in ours):
        tables.append(("wall time [s]", *pivot(grouping, lambda e: _g(e["cost"]["wall_time_s"]))))
    tables += [_reference_table(ours, grouping, name)
               for name in dict.fromkeys(name for e in ours for name in e["reference_errors"])]
    return tables


def _reference_table(ours: list[dict], grouping: Grouping, name: str) -> tuple[str, list[str], list[list[str]]]:
    """One closed-form comparison's error (``analyze.references``), with its relative size."""
    field = next(e["reference_errors"][name]["field"] for e in ours if name in e["reference_errors"])
    unit = _unit(ours, field)

    def cell(e):
        error = e["reference_errors"].get(name)
        return f"{_g(error['max'], 2)} ({_g(error['relative'], 2)})" if error else "–"
    return (f"{error_label(name)} max |{field} − {field}_exact|{f' [{unit}]' if unit else ''} against the closed "
            f"form (relative to max {field}_exact)", *pivot(grouping, cell))


# -- long runs: which formulation wins at which horizon -------------------------------------

def long_runs(entries: list[dict], grouping: Grouping) -> list[tuple[str, dict]]:
    """(row label, run) of a model's runs when they make a race in time, else []: at least two
    rows of one run each, told apart by nothing but the formulation (what follows it, its step
    or tolerance and backend, goes with it), all set one duration of at least LONG_HORIZON.
    The long study (matched cost) is such a set; a tolerance ladder or a sweep over v0 is not."""
    rows = grouping.rows
    ours = [e for e in entries if section_of(e) == grouping.model]
    if len(rows) < 2 or any(len(row["entries"]) != 1 for row in rows.values()):
        return []
    if not any(e["residuals"] for e in ours):  # nothing measured to race in
        return []
    if not all(_formulation_key(k) or k == "file" for row in rows.values() for k in row["key"]):
        return []
    durations = {e["duration"] for e in ours}
    if len(durations) != 1 or None in durations or min(durations) < LONG_HORIZON:
        return []
    return [(label, row["entries"][0]) for label, row in rows.items()]


def _at(entry: dict, horizon: float) -> dict | None:
    """What the run measured up to ``horizon``; None if it did not get there."""
    return next((h for h in entry["horizons"] if math.isclose(h["t"], horizon, rel_tol=SAME_TIME)), None)


def _largest_scaled(measured: dict) -> float | None:
    values = measured["scaled"].values()
    return max(values) if values and all(v is not None for v in values) else None


def _lead(values: dict[str, float | None]) -> tuple[list[str], float] | None:
    """The labels with the smallest value and that value; every label below ROUND_OFF when
    the smallest is (round-off ranks nothing), with the largest of them. None: no value."""
    known = {label: v for label, v in values.items() if v is not None and math.isfinite(v)}
    if not known:
        return None
    if min(known.values()) < ROUND_OFF:
        tied = [label for label, v in known.items() if v < ROUND_OFF]
        return tied, max(known[label] for label in tied)
    best = min(known, key=known.get)
    return [best], known[best]


def _lead_text(lead) -> str:
    if lead is None:
        return "–"
    labels, value = lead
    if value < ROUND_OFF:
        return f"{', '.join(labels)}: at round-off (≤ {_g(value, 2)})"
    return f"{labels[0]} ({_g(value, 2)})"


def horizon_leads(runs: list[tuple[str, dict]]) -> list[tuple[float, dict[str, tuple[list[str], float] | None]]]:
    """Per horizon: for each conserved quantity's drift (by name) and for ``"residual"`` (the
    largest residual / scale), which runs keep it smallest up to then (``_lead``)."""
    duration = runs[0][1]["duration"]
    invariants = list(dict.fromkeys(name for _, e in runs for name in e["invariants"]))
    leads = []
    for horizon in horizons(duration):
        measured = {label: _at(e, horizon) for label, e in runs}
        reached = {label: m for label, m in measured.items() if m is not None}
        found = {name: _lead({label: m["max"].get(name) for label, m in reached.items()}) for name in invariants}
        found["residual"] = _lead({label: _largest_scaled(m) for label, m in reached.items()})
        leads.append((horizon, found))
    return leads


def _horizon_name(horizon: float) -> str:
    return f"{horizon:g} s"


def _who_leads(leads, name: str) -> str:
    """'acceleration up to 100 s, then rattle from 1000 s' (consecutive horizons with the same leader joined)."""
    spans: list[list] = []  # [leader text, first horizon, last horizon]
    for horizon, found in leads:
        lead = found[name]
        who = "no run" if lead is None else ", ".join(md_text(label) for label in lead[0])
        who += " (at round-off)" if lead is not None and lead[1] < ROUND_OFF else ""
        if spans and spans[-1][0] == who:
            spans[-1][2] = horizon
        else:
            spans.append([who, horizon, horizon])
    if len(spans) == 1:
        return f"{spans[0][0]} at every horizon"
    parts = [f"{who} up to {_horizon_name(last)}" if n == 0 else
             f"{who} from {_horizon_name(first)}" + (f" to {_horizon_name(last)}" if last != first else "")
             for n, (who, first, last) in enumerate(spans)]
    return ", then ".join(parts)


def long_run_tables(runs: list[tuple[str, dict]]) -> tuple[list[str], list[tuple[str, list[str], list[list[str]]]]]:
    """(sentences, tables) of one model's long runs: who leads at which horizon, then per
    conserved quantity and for the residuals the values up to each horizon with the growth
    exponents over the whole run."""
    leads = horizon_leads(runs)
    invariants = [name for name in leads[0][1] if name != "residual"]
    residuals = list(dict.fromkeys(name for _, e in runs for name in e["residuals"] if name not in e["invariants"]))
    sentences = [f"smallest max |`{name}`| so far: {_who_leads(leads, name)}." for name in invariants]
    if residuals:
        sentences.append(f"smallest max residual / scale (relative) so far: {_who_leads(leads, 'residual')}.")
    every = [e for _, e in runs]
    header = ["up to t"] + [_header(f"smallest max |{name}|", _unit(every, name)) for name in invariants]
    header += ["smallest max residual / scale (relative)"] if residuals else []
    table = [[_horizon_name(horizon)] + [_lead_text(found[name]) for name in invariants]
             + ([_lead_text(found["residual"])] if residuals else []) for horizon, found in leads]
    tables = [("which formulation wins at which horizon", header, table)]
    columns = [_horizon_name(horizon) for horizon, _ in leads]

    def upto(entry, value_of):
        """The run's value up to each horizon; "stopped" where it stopped before it."""
        cells = []
        for horizon, _ in leads:
            measured = _at(entry, horizon)
            missing = "stopped" if entry["status"] != "ok" else "–"
            cells.append(missing if measured is None else _g(value_of(measured), 2))
        return cells

    for name in invariants:
        rows = [[label, *upto(e, lambda m: m["max"].get(name)), _growth_cell(name)(e)] for label, e in runs]
        tables.append((f"max |{name}|{f' [{u}]' if (u := _unit(every, name)) else ''} up to each horizon, and "
                       "the growth exponent p of its envelope ~ t^p [95% CI], R²", ["run", *columns, "p"], rows))
    if residuals:
        rows = [[label, *upto(e, _largest_scaled), *(_growth_cell(name)(e) for name in residuals)]
                for label, e in runs]
        tables.append(("max residual / scale (relative) up to each horizon (the largest over the residuals), and each "
                       "residual's growth exponent p [95% CI], R²",
                       ["run", *columns, *(f"p of {n}" for n in residuals)], rows))
    return sentences, tables


def _markdown_table(header, rows) -> str:
    def line(cells):
        return "| " + " | ".join(md_text(c).replace("|", "\\|") for c in cells) + " |"
    return "\n".join([line(header), line(["---"] * len(header)), *map(line, rows)])




_NUMBER = re.compile(r"[–≤−+\-]?\s*\d|–$|$")  # how a cell of numbers starts


def _html_table(header, rows) -> str:
    """A column of numbers right-aligned, one of words left-aligned."""
    def number(cell) -> bool:  # a status stands where a number would ('failed'); a phrase is words
        text = str(cell)
        if len(re.findall(r"[A-Za-z]{3,}", text)) >= 3:
            return False
        return bool(_NUMBER.match(text)) or text in ("failed", "interrupted", "truncated", "stopped")
    numeric = [i > 0 and all(number(row[i]) for row in rows) for i in range(len(header))]
    align = lambda i: "" if numeric[i] else ' class="words"'  # noqa: E731
    head = "".join(f"<th{align(i)}>{html.escape(h)}</th>" for i, h in enumerate(header))
    body = "".join("<tr>" + "".join(f"<td{align(i)}>{html.escape(str(c))}</td>" for i, c in enumerate(row)) + "</tr>"
                   for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def md_text(text) -> str:
    """A recording's own words (a reason, a formulation, a file name...) as Markdown that shows
    them as they are and makes nothing of them: one line (line breaks and control characters
    become spaces, so no heading or list can start), no HTML (``&``, ``<``, ``>`` as entities),
    no code, emphasis, link or strike-through (``\\ ` * # ~``, an ``_`` that is not inside a word
    and a ``(`` after ``]`` backslash-escaped). ``_md_inline`` undoes exactly this for the HTML."""
    text = re.sub(r"[\x00-\x1f\x7f\u2028\u2029]+", " ", str(text))
    text = text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    text = re.sub(r"([\\`*#~])", r"\\\1", text)
    text = re.sub(r"(?<![A-Za-z0-9])_|_(?![A-Za-z0-9])", r"\\_", text)
    return text.replace("](", "]\\(")


_MD_ESCAPED = re.compile(r"\\([\\`*#~_(])|&(?:amp|lt|gt);")  # what md_text escapes


def _md_inline(text: str) -> str:
    """The little Markdown the sentences use (**bold**, `code`, and ``md_text``'s escapes), as HTML."""
    literal: list[str] = []  # the escaped characters, held out of the markup's way

    def hold(match) -> str:
        literal.append(match.group(1) or html.unescape(match.group(0)))
        return f"\0{len(literal) - 1}\0"  # md_text leaves no NUL in the text

    text = html.escape(_MD_ESCAPED.sub(hold, text))
    text = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", text)
    text = re.sub(r"`(.+?)`", r"<code>\1</code>", text)
    return re.sub("\0(\\d+)\0", lambda match: html.escape(literal[int(match.group(1))]), text)


# -- the report ---------------------------------------------------------------------------

def _representative(views: list[figures.RunView], grouping: Grouping, entries: list[dict]) -> list[figures.RunView]:
    """Per row of the model's table, its ok run at the rtol closest to REPRESENTATIVE_RTOL
    (log scale), labelled as its row."""
    chosen = []
    by_path = {e["path"]: (v, e) for v, e in zip(views, entries)}
    for label, row in grouping.rows.items():
        ok = [e for e in row["entries"] if e["status"] == "ok" and e["samples"] and _tolerance(e)]
        if ok:
            best = min(ok, key=lambda e: abs(math.log10(e["rtol"] / REPRESENTATIVE_RTOL)))
            chosen.append(replace(by_path[best["path"]][0], label=label))
    return chosen


def build_figures(views: list[figures.RunView], entries: list[dict],
                  progress: bool | None = False) -> list[tuple[str, str, str, bytes]]:
    """(model, file name, caption, PNG bytes) of every figure; ``views[i]`` is the run of
    ``entries[i]``. A formulation has one colour in every figure. ``progress``: a bar per
    figure drawn (None: only on a terminal): drawing is most of a large report's time."""
    plan = _figure_plan(views, entries)
    out = []
    with progress_bar(len(plan), "drawing", "figure", progress) as bar:
        for model, name, caption, draw in plan:
            buffer = io.BytesIO()
            # a Figure without pyplot: rendered by Agg, no display needed; zlib's fastest level
            # (a tenth larger files, half the encoding time: docs/benchmarks.md)
            draw().savefig(buffer, format="png", dpi=90, pil_kwargs={"compress_level": 1})
            out.append((model, name, caption, buffer.getvalue()))
            bar.update()
    return out


def _figure_plan(views: list[figures.RunView], entries: list[dict]) -> list[tuple[str, str, str, Callable]]:
    """(model, file name, caption, a function that draws the Figure) of every figure: all
    of them are known before the first is drawn, so that a progress bar has its total."""
    assign_sections(entries)
    colors = figures.formulation_colors(map(figures.variant, entries))
    plan = []
    for number, model in enumerate(dict.fromkeys(map(section_of, entries))):
        grouping = group(entries, model)
        chosen = _representative(views, grouping, entries)
        stem = f"{number + 1:02d}_{re.sub(r'[^A-Za-z0-9_.-]+', '_', model)}"
        units = _units_of([e for e in entries if section_of(e) == model])
        made = [(f"{stem}_work_precision.png", f"{model}: work-precision (max drift measure against function "
                 "evaluations, over the tolerance ladder)",
                 partial(figures.work_precision, entries, model, partial(_label, grouping), colors, units=units))]
        if chosen:
            rtols = ", ".join(sorted({v.rtol for v in chosen}))
            made.append((f"{stem}_residuals.png", f"{model}: drift in time at rtol {rtols}, log scales, one curve "
                         "per row of the tables", partial(figures.residuals_in_time, chosen, model, colors)))
            made.append((f"{stem}_trajectories.png", f"{model}: trajectories at rtol {rtols}",
                         partial(figures.trajectories, chosen, model, colors)))
        made += _comparison_figures(views, entries, grouping, stem)
        plan += [(model, name, caption, draw) for name, caption, draw in made]
    return plan


def _label(grouping: Grouping, entry: dict) -> str:
    return grouping.label_of[entry["path"]]


def _comparison_figures(views: list[figures.RunView], entries: list[dict], grouping: Grouping,
                        stem: str) -> list[tuple[str, str, Callable]]:
    """A section of several models (one mechanism simulated by MuJoCo and by driftlab, say):
    every kind of run on one work-precision figure and against one time axis, on the drift
    measures they share (``analyze.comparison``). None for a section of one model."""
    ours = [e for e in entries if section_of(e) == grouping.model]
    names = comparison.measures(ours)
    if not comparison.applies(ours) or not names:
        return []

    def line_of(entry: dict) -> str:  # its row, without the knob the line runs over
        key = {k: v for k, v in grouping.rows[grouping.label_of[entry["path"]]]["key"].items()
               if k not in comparison.KNOBS}
        return row_label(entry, key)

    by_path = {e["path"]: v for v, e in zip(views, entries)}
    representatives = comparison.representatives(ours, line_of)
    chosen = [replace(by_path[e["path"]], label=line_of(e)) for e in representatives]
    section = grouping.model
    made = [(f"{stem}_side_by_side_work_precision.png", f"{section}: work-precision of every kind of run on what "
             f"they share ({', '.join(names)}); cost: a simulator's steps (squares; an RK4 step is 4 evaluations), "
             "driftlab's force evaluations (circles); one line per way of running over its tolerances or steps",
             partial(comparison.work_precision, entries, section, line_of))]
    if chosen:
        made.append((f"{stem}_side_by_side_in_time.png", f"{section}: {', '.join(names)} against one time axis, "
                     "one curve per line of the work-precision figure (its run of median cost)",
                     partial(comparison.in_time, chosen, section, names, {line_of(e) for e in representatives
                                                                          if comparison.cost(e)[1] == comparison.STEPS})))
    return made


def _sections(entries: list[dict], unreadable: dict[Path, str]):
    """The report as (kind, payload) items, rendered to Markdown and HTML alike."""
    assign_sections(entries)
    yield "h1", "driftlab drift report"
    models = dict.fromkeys(map(section_of, entries))
    counts = ", ".join(f"{md_text(m)}: {sum(section_of(e) == m for e in entries)}" for m in models)
    yield "p", (f"{len(entries)} runs ({counts}). "
                "Every residual is recomputed from the recorded states with the formulas of the recording's own "
                "model description, evaluated by the analysis side; a conserved quantity's drift is its value "
                "minus its initial one. The growth law is the envelope of |r| (its largest value so far at each "
                "time) fitted as a·t^p on log-log axes (t ≥ 1% of the horizon), not fitted where the residual stays "
                f"below {ROUND_OFF:g} (at round-off). Runs are never merged: each has its own cell. Units are the "
                "model description's; a residual divided by its scale is relative (no unit).")
    if versions_note(entries):
        yield "p", md_text(versions_note(entries))
    yield "h2", "Verdict: which formulation keeps each constraint best, at what cost, and which fail"
    yield "p", ("Per model and drift measure: the row (formulation, and what else tells its runs apart) with the "
                "smallest max |r| over its tolerances (every row at round-off where the best is), that max, its cost, "
                f"and the rows that lose it (above {LOST:g} at every tolerance) or stop. The sections below have "
                "every run's numbers.")
    yield "table", verdict(entries)
    yield "toc", None
    if unreadable:
        yield "h2", "Files left out: they could not be read"
        yield "ul", [md_text(error) for error in unreadable.values()]  # each message names its file
    yield "h2", "Which formulation keeps which constraint, at what cost"
    yield "ul", conclusions(entries)
    long = {model: runs for model in models if (runs := long_runs(entries, group(entries, model)))}
    if long:
        yield "h2", "Long runs: which formulation wins at which horizon"
        yield "p", ("For a model whose runs are one per formulation, differ in nothing else and share a horizon of "
                    f"at least {LONG_HORIZON:g} s (the long study's, at matched cost): up to each horizon (10, 100, "
                    "1000... s, and the runs' end), the run that keeps each conserved quantity's drift smallest, "
                    "and the one that keeps its constraints best: each residual divided by the largest its "
                    "description's scale has been up to then, the largest of these. Below "
                    f"{ROUND_OFF:g} values are round-off and rank nothing: every run there is named. The growth "
                    "exponents are fitted over the whole run, as below.")
        for model, runs in long.items():
            yield "h3", md_text(model)
            sentences, tables = long_run_tables(runs)
            yield "ul", sentences
            for title, header, rows in tables:
                yield "h4", f"{md_text(model)}: {title}"
                yield "table", (header, rows)
    failed = failures(entries)
    if failed:
        yield "h2", "Runs that did not finish, and what carrying on past a singularity does (their own words)"
        yield "ul", failed
    disagreeing = [e for e in entries if not e["recorded_residuals_agree"]]
    yield "h2", "Independent check of the recorded residual channels"
    yield "p", (f"All {len(entries)} runs' recorded residual and extra channels agree with the recomputed ones "
                f"within {AGREEMENT:g} (relative to max(1, |r|))." if not disagreeing else
                f"{len(disagreeing)} runs DISAGREE with the recomputed channels: " + "; ".join(
                    f"{md_text(e['file'])}: " + ", ".join(f"{md_text(k)} {_g(v, 2)}" for k, v
                                                          in e["recorded_disagreement"].items()
                                                          if v is None or v > AGREEMENT) for e in disagreeing))
    for model in models:
        grouping = group(entries, model)
        yield "h2", md_text(model)
        ours = [e for e in entries if section_of(e) == model]
        yield "p", md_text(_settings_sentence(grouping, len(ours), _units_of(ours)))
        for title, header, rows in model_tables(entries, grouping):
            yield "h3", title  # fixed words and residual names (identifiers: nothing to escape)
            yield "table", (header, rows)
        yield "figures", model


def slug(text: str, taken: dict[str, int]) -> str:
    """A heading's anchor as GitHub makes it (lower case, punctuation dropped, spaces as
    hyphens, '-1', '-2'... for a repeat), so that the links work in report.md there too."""
    plain = re.sub(r"<[^>]+>", "", _md_inline(text))
    base = re.sub(r"[^\w\- ]", "", html.unescape(plain).lower()).replace(" ", "-")
    n = taken.get(base, 0)
    taken[base] = n + 1
    return base if n == 0 else f"{base}-{n}"


def render(entries: list[dict], images: list[tuple[str, str, str, bytes]],
           unreadable: dict[Path, str] | None = None) -> tuple[str, str]:
    """(Markdown, HTML) of the report; the HTML embeds the images, the Markdown links them."""
    md, body = [], []
    items = list(_sections(entries, unreadable or {}))
    taken: dict[str, int] = {}
    anchors = [slug(payload, taken) if kind in ("h1", "h2", "h3", "h4") else None for kind, payload in items]
    toc = next((i for i, (kind, _) in enumerate(items) if kind == "toc"), len(items))
    contents = [(payload, anchor) for (kind, payload), anchor in list(zip(items, anchors))[toc:] if kind == "h2"]
    for (kind, payload), anchor in zip(items, anchors):
        if kind in ("h1", "h2", "h3", "h4"):
            level = int(kind[1])
            md.append(f"{'#' * level} {payload}\n")
            body.append(f'<{kind} id="{anchor}">{_md_inline(payload)}</{kind}>')
        elif kind == "toc":
            md.append("**Contents**\n\n" + "\n".join(f"- [{title}](#{a})" for title, a in contents) + "\n")
            body.append('<nav><strong>Contents</strong><ul>' + "".join(
                f'<li><a href="#{a}">{_md_inline(title)}</a></li>' for title, a in contents) + "</ul></nav>")
        elif kind == "p":
            md.append(payload + "\n")
            body.append(f"<p>{_md_inline(payload)}</p>")
        elif kind == "ul":
            md.append("\n".join(f"- {line}" for line in payload) + "\n")
            body.append("<ul>" + "".join(f"<li>{_md_inline(line)}</li>" for line in payload) + "</ul>")
        elif kind == "table":
            md.append(_markdown_table(*payload) + "\n")
            body.append(_html_table(*payload))
        elif kind == "figures":
            for name, caption, png in (i[1:] for i in images if i[0] == payload):
                md.append(f"![{caption}](figures/{name})\n")
                data = base64.b64encode(png).decode("ascii")
                body.append(f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
                            f"<figcaption>{html.escape(caption)}</figcaption></figure>")
    style = ("body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;line-height:1.4}"
             "table{border-collapse:collapse;font-size:0.85em;margin:0.5em 0 1.5em}"
             "td,th{border:1px solid #ccc;padding:2px 6px;text-align:right;vertical-align:top}.words{text-align:left}"
             "th{background:#f4f4f4}nav{background:#fafafa;border:1px solid #ddd;padding:0.5em 1em;margin:1em 0}"
             "img{max-width:100%}figure{margin:1em 0}code{background:#f4f4f4}")
    page = (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>driftlab drift report</title>"
            f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")
    return "\n".join(md), page


def write_report(recordings: Iterable[Recording], out: str | Path, progress: bool | None = False,
                 unreadable: Mapping[Path, str] | None = None) -> dict[str, Path]:
    """Write out/report.html, out/report.md (+ out/figures/*.png) and out/summary.json.

    The runs are measured one after the other and only their summaries and ``RunView``s are
    kept: given ``load_each(...)`` (as ``analyze report`` gives it), memory holds one run at a time.
    ``unreadable``: the files ``load_each(paths, unreadable)`` skipped (filled as the runs are
    read); the report names them, and is not written when no file could be read."""
    out = Path(out)
    made = [folder for folder in (out / "figures", *(out / "figures").parents) if not folder.exists()]
    try:
        (out / "figures").mkdir(parents=True, exist_ok=True)
        probe = tempfile.TemporaryFile(dir=out)
        probe.close()
    except OSError as error:
        raise OutputError(f"{out}: cannot write the report there: {error.strerror or error}") from None
    entries, views = [], []
    try:
        for recording in one_at_a_time(recordings, progress):
            drift = measure(recording)
            entries.append(run_summary(recording, drift))
            views.append(figures.view(recording, drift))
            del recording  # before the next file is read
        if unreadable and not entries:
            raise NoReadableRecording(f"none of the {len(unreadable)} files could be read")
    except BaseException:  # a bad recording: leave no empty report folder behind
        for folder in made:  # innermost first
            folder.rmdir()
        raise
    images = build_figures(views, entries, progress)
    markdown, page = render(entries, images, dict(unreadable or {}))
    paths = {"html": out / "report.html", "markdown": out / "report.md", "json": out / "summary.json"}
    try:
        for _, name, _, png in images:
            write_atomic(out / "figures" / name, png)
        write_atomic(paths["markdown"], markdown.encode())
        write_atomic(paths["json"], (json.dumps(entries, indent=2, allow_nan=False) + "\n").encode())
        write_atomic(paths["html"], page.encode())
    except OSError as error:
        raise OutputError(f"{out}: cannot write the report: {error.strerror or error}") from None
    return paths
