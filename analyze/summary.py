"""One entry per run: what it was, whether it finished, what it cost, how far it drifted.

``run_summary`` is the one code path behind ``analyze summary`` (table and ``--json``),
``summary.json`` in the report, and ``summarize`` (the same, flattened into a DataFrame):

    >>> import analyze
    >>> runs = analyze.load_all(["recordings/"])
    >>> entry = analyze.run_summary(runs[0])
    >>> entry["residuals"]["position_residual"]["max"], entry["residuals"]["position_residual"]["growth"]["p"]
    >>> table = analyze.summarize(runs)       # columns "residuals.position_residual.max", "cost.nfev", ...
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Sized

import pandas as pd

from analyze.drift import AGREEMENT, ROUND_OFF, Drift, cost, measure
from analyze.output import printable
from analyze.recordings import Recording
from analyze.sections import assign_sections, description_digest, description_mechanism, sections
from analyze.text import progress_bar, shorten

NOT_MEASURED = "n/a"  # a measure the run's description does not have (another model of its mechanism)
REASON_WIDTH = 80  # characters of a failed run's reason in the terminal table


def _number(text: str | None) -> float | None:
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def run_summary(rec: Recording, drift: Drift | None = None) -> dict:
    """Every per-run metric, as plain JSON-ready data (None for what does not apply);
    ``drift``: the run's ``measure``, if already taken."""
    meta = rec.metadata
    drift = drift or measure(rec)
    check = drift.check
    return _clean({
        "file": rec.path.name, "path": str(rec.path), "model": rec.model,
        "mechanism": description_mechanism(rec.description), "description": description_digest(rec.description),
        "formulation": rec.formulation,
        "options": {key[len("option."):]: value for key, value in sorted(meta.items()) if key.startswith("option.")},
        "simulator": meta.get("simulator", ""),  # another simulator's name, for a run recorded through the logging API
        "method": meta.get("method", ""), "backend": meta.get("backend", ""), "rtol": _number(meta.get("rtol")),
        "atol": _number(meta.get("atol")), "duration": _number(meta.get("duration")),
        "sample_dt": _number(meta.get("sample_dt")), "parameters": dict(rec.parameters),
        "initial": {key[len("initial."):]: _number(value) for key, value in meta.items() if key.startswith("initial.")},
        "status": rec.status, "reason": rec.reason,
        "diagnosis": meta.get("diagnosis", ""), "samples": len(rec.data), "cost": cost(rec),
        "residuals": {name: {**stats, "growth": stats["growth"] and stats["growth"].as_dict()}
                      for name, stats in drift.residuals.items()},
        "invariants": [e.drift_name for e in rec.description.extras if e.conserved],  # which residuals are drifts
        "units": rec.description.measure_units,  # field, drift measure, parameter -> unit, as described
        "reference_errors": drift.references,  # per closed-form comparison that applies (analyze.references)
        "horizons": drift.by_horizon,
        "recorded_residuals_agree": all(d <= AGREEMENT for d in check.values()), "recorded_disagreement": check,
    })


def settings(entry: dict) -> dict[str, str]:
    """Everything that makes a run the run it is, as text by key (``rtol``, ``option.omega``,
    ``parameter.v0``, ``initial.x``): the model, its parameters and initial state, the
    formulation and its options, the method, backend, tolerances, duration and sample grid.
    Two runs with the same settings are the same run."""
    def number(value) -> str:
        return "" if value is None else f"{value:g}"
    return {"model": entry["model"], "formulation": entry["formulation"],
            **{f"option.{key}": value for key, value in entry["options"].items()},
            "method": entry["method"], "backend": entry["backend"], "rtol": number(entry["rtol"]),
            "atol": number(entry["atol"]), "duration": number(entry["duration"]),
            "sample_dt": number(entry["sample_dt"]) or "solver steps",
            **{f"parameter.{name}": number(value) for name, value in entry["parameters"].items()},
            **{f"initial.{name}": number(value) for name, value in entry["initial"].items()}}


def setting_label(key: str) -> str:
    """How a setting is named to a reader: ``omega``, ``v0``, ``x0``, ``rtol``."""
    kind, _, name = key.partition(".")
    return {"option": name, "parameter": name, "initial": f"{name}0"}.get(kind, key) if name else key


def error_label(name: str) -> str:
    """How a reference error is named to a reader: ``tension_error`` -> "tension error"."""
    return name.replace("_", " ")


def growth_text(residual: dict) -> str:
    """A residual's growth law as text: exponent, 95% CI and R²; "at round-off" where the
    residual never left round-off (a law fitted to it would describe the noise)."""
    growth = residual["growth"]
    if residual["max"] is not None and residual["max"] < ROUND_OFF:
        return "at round-off"
    if growth is None:
        return "-"
    return f"{growth['p']:.2f} [{growth['ci'][0]:.2f}, {growth['ci'][1]:.2f}] R² {growth['r2']:.2f}"


def _clean(value):
    """NaN and infinities are not JSON: they become None."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def run_summaries(recordings: Iterable[Recording], progress: bool | None = False) -> list[dict]:
    """``run_summary`` of each run, each with its ``section`` (``analyze.sections``);
    ``progress``: a tqdm bar (None: only on a terminal). With ``load_each(...)`` one run at a
    time is in memory."""
    entries = []
    for recording in one_at_a_time(recordings, progress):
        entries.append(run_summary(recording))
        del recording  # before the next file is read
    return assign_sections(entries)  # which runs go together depends on all of them


def one_at_a_time(recordings: Iterable[Recording], progress: bool | None) -> Iterator[Recording]:
    """``recordings`` with a tqdm bar (its total from ``__len__`` where there is one),
    keeping no reference to a run once the caller moves on (``tqdm(recordings)`` would keep
    the last one while the next file is read; the caller must ``del`` its own)."""
    total = len(recordings) if isinstance(recordings, Sized) else None
    with progress_bar(total, "analysing", "run", progress) as bar:
        for recording in recordings:
            yield recording
            del recording
            bar.update()


def summarize(recordings: Iterable[Recording]) -> pd.DataFrame:
    """``run_summary`` of every run, flattened: one row per run, dotted column names."""
    return flatten(run_summaries(recordings))


def flatten(entries: list[dict]) -> pd.DataFrame:
    """Entries -> DataFrame: nested keys joined with dots, the growth CI as two columns."""
    def growth(law):
        law = law or {}
        low, high = law.get("ci") or (None, None)
        return {"p": law.get("p"), "ci_low": low, "ci_high": high, "r2": law.get("r2")}

    rows = [{**{k: v for k, v in e.items()
                if k not in ("recorded_disagreement", "parameters", "initial", "invariants", "horizons", "units")},
             "parameters": e["parameters"], "initial": e["initial"],
             "options": " ".join(f"{k}={v}" for k, v in e["options"].items()),
             "residuals": {name: {**res, "growth": growth(res["growth"])} for name, res in e["residuals"].items()}}
            for e in entries]
    return pd.json_normalize(rows)


# -- the terminal table ---------------------------------------------------------------------

def _g(value, digits=3) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}g}"


def terminal_table(entries: list[dict]) -> str:
    """Per section (a mechanism, or a model: ``analyze.sections``): one row per run with its
    file, status (and a failed run's reason), cost, then per drift measure max / final / RMS
    and the growth exponent with its 95% CI and R². A measure a run's description does not
    have reads "n/a", and a line under the table says which."""
    blocks = []
    for section, ours in sections(assign_sections(entries)).items():
        rows = []
        mixed = len({e["model"] for e in ours}) > 1
        for e in ours:
            row = {"file": e["file"]} | ({"model": e["model"]} if mixed else {}) | {"formulation": e["formulation"],
                   "options": " ".join(f"{k}={v}" for k, v in e["options"].items()),
                   "method": e["method"], "rtol": _g(e["rtol"], 2), "status": e["status"]}
            if any(x["status"] != "ok" for x in ours):
                reason = e["reason"] if e["status"] != "ok" else ""
                row["reason"] = shorten(reason, REASON_WIDTH)
            row |= {"steps": _g(e["cost"]["steps"], 9), "nfev": _g(e["cost"]["nfev"], 9)}
            if any(x["cost"]["wall_time_s"] is not None for x in entries):
                row["wall s"] = _g(e["cost"]["wall_time_s"])
            for name, res in e["residuals"].items():
                short = name.replace("_residual", "").replace("_", " ")
                row[f"{short} max"] = _g(res["max"])
                row[f"{short} final"] = _g(res["final"])
                row[f"{short} rms"] = _g(res["rms"])
                row[f"{short} p [95% CI] R²"] = growth_text(res).replace(" R² ", " ")
            for name in dict.fromkeys(name for x in ours for name in x["reference_errors"]):
                row[error_label(name).replace(" error", " err")] = _g(e["reference_errors"].get(name, {}).get("max"))
            row["check"] = "ok" if e["recorded_residuals_agree"] else "DISAGREES"
            rows.append({key: printable(value) if isinstance(value, str) else value for key, value in row.items()})
        table = pd.DataFrame(rows)
        table = table[[*[c for c in table.columns if c != "check"], "check"]]  # the check last, as for one model
        missing = [column for column in table.columns if table[column].isna().any()]
        block = f"{printable(section)}:\n{table.fillna(NOT_MEASURED).to_string(index=False)}\n"
        if missing:
            block += (f"({NOT_MEASURED}: the run's model description has no such measure; runs of one mechanism "
                      "are compared on what they share)\n")
        blocks.append(block)
    return "\n".join(blocks)
