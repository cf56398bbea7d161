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
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path
from statistics import median

import matplotlib.pyplot as plt

from analyze import figures
from analyze.drift import AGREEMENT, RESIDUALS, measure
from analyze.recordings import Recording
from analyze.summary import one_at_a_time, run_summary

ROUND_OFF = 1e-12  # below this a residual is kept "to round-off"
LOST = 1e-2  # above this at every tolerance a residual is "lost"
GOOD_FIT = 0.8  # R^2 from which a growth exponent is read as a law
DRIFT_P = 0.3  # an envelope growing faster than t^0.3 drifts; slower is bounded
AT_TOLERANCE = 10  # a residual that stays below 10 x rtol is held "within the tolerance"


class OutputError(ValueError):
    """The output folder cannot be written; the message names it."""


def _write_atomic(path: Path, data: bytes) -> None:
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


def _g(value, digits=3) -> str:
    return "–" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}g}"


# -- what the numbers say, in words ---------------------------------------------------------

def _verdict(runs: list[dict], name: str) -> str:
    maxima = [e["residuals"][name]["max"] for e in runs if e["residuals"].get(name, {}).get("max") is not None]
    if not maxima:
        return f"`{name}`: no samples"
    laws = [e["residuals"][name]["growth"] for e in runs if e["residuals"][name]["growth"]]
    fitted = [g for g in laws if g["r2"] >= GOOD_FIT]
    if max(maxima) < ROUND_OFF:
        return f"keeps `{name}` to round-off (max {_g(max(maxima), 2)})"
    if min(maxima) > LOST:
        return f"loses `{name}` at every tolerance (max {_g(min(maxima), 2)} to {_g(max(maxima), 2)})"
    per_rtol = max(e["residuals"][name]["max"] / e["rtol"] for e in runs if e["rtol"])
    if fitted and median(g["p"] for g in fitted) > DRIFT_P:
        ps = [g["p"] for g in fitted]
        law = f"t^p, p = {min(ps):.2f} to {max(ps):.2f} (R² ≥ {min(g['r2'] for g in fitted):.2f})"
        if per_rtol <= AT_TOLERANCE:
            return f"holds `{name}` within {per_rtol:.2g} × rtol, though its envelope still grows as {law}"
        return f"lets `{name}` drift as {law}, up to {per_rtol:.3g} × rtol by the end"
    return f"keeps `{name}` bounded, at the tolerance's level (max {per_rtol:.2g} × rtol)"


def conclusions(entries: list[dict]) -> list[str]:
    """One sentence per model and formulation: which constraint it keeps, at what cost."""
    lines = []
    for model in dict.fromkeys(e["model"] for e in entries):
        ours = [e for e in entries if e["model"] == model]
        baseline = {e["rtol"]: e["cost"]["nfev"] for e in ours
                    if e["formulation"] == "acceleration" and e["status"] == "ok" and e["cost"]["nfev"]}
        for label in dict.fromkeys(map(figures.variant, ours)):
            runs = [e for e in ours if figures.variant(e) == label]
            ok = [e for e in runs if e["status"] == "ok" and e["samples"]]
            if not ok:
                lines.append(f"**{model}, {label}** fails at once"
                             + (" (its diagnosis: below)." if runs[0]["reason"] else ", with no reason recorded."))
                continue
            ratios = [e["cost"]["nfev"] / baseline[e["rtol"]] for e in ok
                      if e["rtol"] in baseline and e["cost"]["nfev"]]
            cost = (f"; it costs {median(ratios):.2g}× the function evaluations of `acceleration` at the same rtol "
                    f"(median over {len(ratios)} tolerances)") if ratios and label != "acceleration" else (
                f"; {_g(min(e['cost']['nfev'] for e in ok), 3)} to {_g(max(e['cost']['nfev'] for e in ok), 3)} "
                "function evaluations over the tolerances" if ok[0]["cost"]["nfev"] else "")
            verdicts = "; ".join(_verdict(ok, name) for name in RESIDUALS.get(model, ()))
            lines.append(f"**{model}, {label}** {verdicts}{cost}.")
    return lines


def velocity_failure(entries: list[dict]) -> list[str]:
    """The failed velocity-level runs' own explanation, and what lstsq made of it."""
    lines = []
    for e in entries:
        if e["formulation"] == "velocity-naive" and e["status"] == "failed":
            lines.append(f"**{e['model']}** (`{e['file']}`) stopped: {e['reason']}")
    for model in dict.fromkeys(e["model"] for e in entries):
        carried = [e for e in entries if e["model"] == model and e["formulation"] == "velocity-naive"
                   and e["status"] == "ok" and e["diagnosis"]]
        if carried:
            worst = {name: max(e["residuals"][name]["max"] or 0 for e in carried) for name in RESIDUALS[model]
                     if name != "energy_drift"}
            stopped = {e["reason"] for e in entries if e["model"] == model and e["status"] == "failed"}
            said = ("the same diagnosis" if any(carried[0]["diagnosis"] in r for r in stopped)
                    else f"the diagnosis '{carried[0]['diagnosis']}'")
            lines.append(f"**{model}, on_singular=lstsq** ({len(carried)} runs) carried on past {said}, "
                         "as MATLAB/Octave do; the least-squares solution then "
                         f"violates the constraints whatever the tolerance: "
                         + ", ".join(f"max |{n}| = {_g(v)}" for n, v in worst.items()) + ".")
    return lines


# -- tables -----------------------------------------------------------------------------------

def pivot(entries: list[dict], model: str, cell) -> tuple[list[str], list[list[str]]]:
    """Formulation x tolerance: rows are formulations, columns rtol, cells ``cell(entry)``."""
    ours = [e for e in entries if e["model"] == model]
    rtols = sorted({e["rtol"] for e in ours if e["rtol"] is not None}, reverse=True)
    header = ["formulation"] + [f"rtol {r:g}" for r in rtols]
    rows = []
    for label in dict.fromkeys(map(figures.variant, ours)):
        by_rtol = {e["rtol"]: e for e in ours if figures.variant(e) == label}
        rows.append([label] + [cell(by_rtol[r]) if r in by_rtol else "" for r in rtols])
    return header, rows


def _residual_cell(name):
    def cell(e):
        res = e["residuals"].get(name)
        return "failed" if e["status"] != "ok" else _g(res["max"] if res else None, 2)
    return cell


def _growth_cell(name):
    def cell(e):
        g = (e["residuals"].get(name) or {}).get("growth")
        return "–" if not g else f"{g['p']:.2f} [{g['ci'][0]:.2f}, {g['ci'][1]:.2f}] R² {g['r2']:.2f}"
    return cell


def model_tables(entries: list[dict], model: str) -> list[tuple[str, list[str], list[list[str]]]]:
    tables = [(f"max |{name}|", *pivot(entries, model, _residual_cell(name))) for name in RESIDUALS[model]]
    tables += [(f"growth exponent p of |{name}|'s envelope ~ t^p [95% CI], R²",
                *pivot(entries, model, _growth_cell(name))) for name in RESIDUALS[model]]
    tables.append(("function evaluations (steps)", *pivot(entries, model, lambda e: (
        f"{_g(e['cost']['nfev'], 6)} ({_g(e['cost']['steps'], 6)})"))))
    if any(e["cost"]["wall_time_s"] for e in entries if e["model"] == model):
        tables.append(("wall time [s]", *pivot(entries, model, lambda e: _g(e["cost"]["wall_time_s"]))))
    if any(e["tension_error"] for e in entries if e["model"] == model):
        tables.append(("tension error max |R − R_exact| (relative to max R_exact)", *pivot(entries, model, lambda e: (
            f"{_g(e['tension_error']['max'], 2)} ({_g(e['tension_error']['relative'], 2)})"
            if e["tension_error"] else "–"))))
    return tables


def _markdown_table(header, rows) -> str:
    def line(cells):
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"
    return "\n".join([line(header), line(["---"] * len(header)), *map(line, rows)])


def _html_table(header, rows) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _md_inline(text: str) -> str:
    """The little Markdown the sentences use (**bold**, `code`), as HTML."""
    import re
    text = html.escape(text)
    text = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", text)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", text)


# -- the report ---------------------------------------------------------------------------

def _representative(views: list[figures.RunView], entries: list[dict], model: str,
                    target: float = 1e-6) -> list[figures.RunView]:
    """The ok runs of one model at the tolerance closest to ``target`` (log scale)."""
    ok = [(v, e) for v, e in zip(views, entries) if e["model"] == model and e["status"] == "ok" and e["samples"]
          and e["rtol"]]
    if not ok:
        return []
    best = min({e["rtol"] for _, e in ok}, key=lambda r: abs(math.log10(r / target)))
    return [v for v, e in ok if e["rtol"] == best]


def build_figures(views: list[figures.RunView], entries: list[dict]) -> list[tuple[str, str, bytes]]:
    """(file name, caption, PNG bytes) of every figure; ``views[i]`` is the run of ``entries[i]``."""
    out = []
    for model in dict.fromkeys(e["model"] for e in entries):
        if model not in RESIDUALS:
            continue
        chosen = _representative(views, entries, model)
        made = [(f"{model}_work_precision.png", f"{model}: work-precision (max residual against function "
                 "evaluations, over the tolerance ladder)", figures.work_precision(entries, model))]
        if chosen:
            made.append((f"{model}_residuals.png", f"{model}: residuals in time, log scales, formulations overlaid",
                         figures.residuals_in_time(chosen, model)))
            made.append((f"{model}_trajectories.png", f"{model}: trajectories", figures.trajectories(chosen, model)))
        for name, caption, fig in made:
            buffer = io.BytesIO()
            fig.savefig(buffer, format="png", dpi=90)
            plt.close(fig)
            out.append((name, caption, buffer.getvalue()))
    return out


def _sections(entries: list[dict]):
    """The report as (kind, payload) items, rendered to Markdown and HTML alike."""
    yield "h1", "driftlab drift report"
    models = dict.fromkeys(e["model"] for e in entries)
    counts = ", ".join(f"{m}: {sum(e['model'] == m for e in entries)}" for m in models)
    yield "p", (f"{len(entries)} runs ({counts}). "
                "Every residual is recomputed from the recorded states with the analysis side's own formulas; "
                "the growth law is the envelope max_{s≤t} |r(s)| fitted as a·t^p on log-log "
                "(t ≥ 1% of the horizon).")
    yield "h2", "Which formulation keeps which constraint, at what cost"
    yield "ul", conclusions(entries)
    failure = velocity_failure(entries)
    if failure:
        yield "h2", "Why the velocity-level formulation fails (from the runs' own diagnostics)"
        yield "ul", failure
    disagreeing = [e for e in entries if not e["recorded_residuals_agree"]]
    yield "h2", "Independent check of the recorded residual channels"
    yield "p", (f"All {len(entries)} runs' recorded residual channels agree with the recomputed ones within "
                f"{AGREEMENT:g} (relative to max(1, |r|))." if not disagreeing else
                f"{len(disagreeing)} runs DISAGREE with the recomputed residuals: " + "; ".join(
                    f"{e['file']}: " + ", ".join(f"{k} {v:.2g}" for k, v in e["recorded_disagreement"].items()
                                                 if v > AGREEMENT) for e in disagreeing))
    for model in models:
        if model not in RESIDUALS:
            continue
        yield "h2", f"{model}"
        for title, header, rows in model_tables(entries, model):
            yield "h3", title
            yield "table", (header, rows)
        yield "figures", model


def render(entries: list[dict], images: list[tuple[str, str, bytes]]) -> tuple[str, str]:
    """(Markdown, HTML) of the report; the HTML embeds the images, the Markdown links them."""
    md, body = [], []
    for kind, payload in _sections(entries):
        if kind in ("h1", "h2", "h3"):
            level = int(kind[1])
            md.append(f"{'#' * level} {payload}\n")
            body.append(f"<{kind}>{html.escape(payload)}</{kind}>")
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
            for name, caption, png in (i for i in images if i[0].startswith(f"{payload}_")):
                md.append(f"![{caption}](figures/{name})\n")
                data = base64.b64encode(png).decode("ascii")
                body.append(f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
                            f"<figcaption>{html.escape(caption)}</figcaption></figure>")
    style = ("body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;line-height:1.4}"
             "table{border-collapse:collapse;font-size:0.85em;margin:0.5em 0 1.5em}"
             "td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}td:first-child{text-align:left}"
             "img{max-width:100%}figure{margin:1em 0}code{background:#f4f4f4}")
    page = (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>driftlab drift report</title>"
            f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")
    return "\n".join(md), page


def write_report(recordings: Iterable[Recording], out: str | Path, progress: bool | None = False) -> dict[str, Path]:
    """Write out/report.html, out/report.md (+ out/figures/*.png) and out/summary.json.

    The runs are measured one after the other and only their summaries and ``RunView``s are
    kept: given ``load_each(...)`` (as ``analyze report`` gives it), memory holds one run at a time."""
    out = Path(out)
    try:
        (out / "figures").mkdir(parents=True, exist_ok=True)
        probe = tempfile.TemporaryFile(dir=out)
        probe.close()
    except OSError as error:
        raise OutputError(f"{out}: cannot write the report there: {error.strerror or error}") from None
    entries, views = [], []
    for recording in one_at_a_time(recordings, progress):
        drift = measure(recording)
        entries.append(run_summary(recording, drift))
        views.append(figures.view(recording, drift))
        del recording  # before the next file is read
    images = build_figures(views, entries)
    markdown, page = render(entries, images)
    paths = {"html": out / "report.html", "markdown": out / "report.md", "json": out / "summary.json"}
    try:
        for name, _, png in images:
            _write_atomic(out / "figures" / name, png)
        _write_atomic(paths["markdown"], markdown.encode())
        _write_atomic(paths["json"], (json.dumps(entries, indent=2, allow_nan=False) + "\n").encode())
        _write_atomic(paths["html"], page.encode())
    except OSError as error:
        raise OutputError(f"{out}: cannot write the report: {error.strerror or error}") from None
    return paths
