"""Which runs the report and the summary put together: one section per mechanism.

Runs go together when they describe the same thing. A run whose model description declares a
``mechanism`` (a MuJoCo model and driftlab's declaration of it, two declarations of one
mechanism) is in that mechanism's section, whatever its model's name (the section is titled by
the mechanism when it holds several descriptions, else by the model's name). The other runs are in
their model's section; but two descriptions of one model name that differ in what the
analysis reads (the fields, the residuals' and extras' formulas: a constraint renamed ``rod``
-> ``cable``) are two models, each in a section of its own, told apart by their description's
digest. Within a section the runs are compared on what they share.

    >>> from analyze.sections import assign_sections, section_of
    >>> assign_sections(entries)        # sets entry["section"] on run_summary entries
    >>> section_of(entries[0])          # 'four-bar', or 'my-crane', or 'swing (description 3f2a91c0)'
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable

from analyze.description import Description

DIGEST_CHARACTERS = 8


def description_digest(description: Description) -> str:
    """A short digest of what the analysis reads of a description: the recorded fields, every
    residual's formula, scale and level, every extra's formula and whether it is conserved, and
    the mechanism. Two recordings with the same digest are measured the same way."""
    read = {"fields": list(description.fields), "mechanism": description_mechanism(description),
            "residuals": [[r.name, r.expression.text, r.scale.text, r.level] for r in description.residuals],
            "extras": [[e.name, e.expression.text, e.conserved] for e in description.extras]}
    return hashlib.sha256(json.dumps(read, sort_keys=True).encode()).hexdigest()[:DIGEST_CHARACTERS]


def description_mechanism(description: Description) -> str:
    """The description's declared mechanism ('' when it declares none)."""
    return getattr(description, "mechanism", "") or ""


def assign_sections(entries: Iterable[dict]) -> list[dict]:
    """Set ``entry["section"]`` on every ``run_summary`` entry (and return them). Runs that
    declare one mechanism are one section, titled by the mechanism when they are of several
    descriptions (else by their model's name: one description needs no other word); every other
    run is in its model's section, titled by the model's name, with its description's digest
    when one folder holds several descriptions of that name. Two sections never share a title."""
    entries = list(entries)

    def key(e: dict) -> tuple:
        return ("mechanism", e["mechanism"]) if e.get("mechanism") else ("model", e["model"], e.get("description", ""))

    groups: dict[tuple, list[dict]] = {}
    for e in entries:
        groups.setdefault(key(e), []).append(e)
    digests: dict[str, set[str]] = {}
    for k in groups:
        if k[0] == "model":
            digests.setdefault(k[1], set()).add(k[2])

    def title(k: tuple, ours: list[dict], plain: bool) -> str:
        if k[0] == "mechanism":
            versions = {(e["model"], e.get("description", "")) for e in ours}
            return ours[0]["model"] if plain and len(versions) == 1 else k[1]
        return k[1] if plain and len(digests[k[1]]) == 1 else f"{k[1]} (description {k[2]})"

    titles = {k: title(k, ours, plain=True) for k, ours in groups.items()}
    clashing = {t for t in titles.values() if list(titles.values()).count(t) > 1}
    for k, ours in groups.items():
        name = titles[k]
        if name in clashing:  # a mechanism named as a model, say: each says what it is
            name = f"{k[1]} (mechanism)" if k[0] == "mechanism" else title(k, ours, plain=False)
        for e in ours:
            e["section"] = name
    return entries


def section_of(entry: dict) -> str:
    """The section of an entry (its model's name where ``assign_sections`` has not run)."""
    return entry.get("section") or entry["model"]


def sections(entries: Iterable[dict]) -> dict[str, list[dict]]:
    """Section title -> its entries, in the order the sections first appear."""
    found: dict[str, list[dict]] = {}
    for e in entries:
        found.setdefault(section_of(e), []).append(e)
    return found


def versions_note(entries: list[dict]) -> str:
    """A sentence on the model names recorded with several descriptions (and so reported as
    several models), '' when there is none."""
    by_name: dict[str, set[str]] = {}
    for e in entries:
        if not e.get("mechanism"):
            by_name.setdefault(e["model"], set()).add(section_of(e))
    split = {name: titles for name, titles in by_name.items() if len(titles) > 1}
    if not split:
        return ""
    parts = [f"{name} ({len(titles)} descriptions)" for name, titles in split.items()]
    return ("Recordings of one model name with different descriptions (different fields or formulas) are reported "
            "as different models, one section each, named by their description's digest, since they declare no "
            f"common mechanism: {', '.join(parts)}.")


def shared_measures(entries: list[dict]) -> list[str]:
    """The drift measures every run of ``entries`` with any measure has (a section's common ground)."""
    measured = [e for e in entries if e["residuals"]]
    if not measured:
        return []
    names = list(dict.fromkeys(name for e in measured for name in e["residuals"]))
    return [name for name in names if all(name in e["residuals"] for e in measured)]


__all__ = ["assign_sections", "description_digest", "section_of", "sections", "shared_measures", "versions_note"]
