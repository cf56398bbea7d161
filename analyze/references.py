"""Closed-form references: a recorded field compared with a known solution, where the run's
description asks for it and the solution's premises hold.

A description names its comparisons (``references``, docs/model-description.md): a name for
the error (``tension_error``), the recorded field (``R``), a closed form by the name it is
registered under here and, where the model's names are not the closed form's, which
parameter or field each of its inputs is. Nothing here knows a model: any model whose
description names a closed form gets the comparison. The built-in closed forms register
themselves when their module (``BUILT_IN``) is first needed. The error is measured with the
rest of the drift (``analyze.measure(run).references``: name -> max, relative, final, field,
unit; ``reference_curves``: name -> the error over time).

    >>> from analyze import references
    >>> references.register("my_closed_form", MyClosedForm())   # before the recordings are measured
    >>> [c.name for c in references.comparisons(run)]            # those that apply to this run

A closed form (``ClosedForm``) says which inputs it reads from the run's parameters and which
from its initial state, whether its premises hold for their values, and its solution.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np


class ClosedForm(Protocol):
    """A solution known in closed form, by what it needs and what it gives."""

    parameters: tuple[str, ...]  # its inputs taken from the run's parameters
    initial: tuple[str, ...]  # its inputs taken from the run's initial state (``initial.<field>`` of the run record)
    quantities: tuple[str, ...]  # what it gives, each comparable with a recorded field

    def applies(self, values: Mapping[str, float]) -> bool:
        """Whether its premises hold for these input values (by its own input names)."""

    def solution(self, quantity: str, t: np.ndarray, values: Mapping[str, float]) -> np.ndarray:
        """``quantity`` at the times ``t``."""


BUILT_IN = ("analyze.exact",)  # modules that register closed forms (scipy's special functions: loaded when needed)
_CLOSED_FORMS: dict[str, ClosedForm] = {}
_loaded = False


def register(name: str, closed_form: ClosedForm) -> None:
    """Add a closed form that descriptions may name (``references[].closed_form``)."""
    _CLOSED_FORMS[name] = closed_form


def _registered() -> dict[str, ClosedForm]:
    global _loaded
    if not _loaded:
        for module in BUILT_IN:
            importlib.import_module(module)
        _loaded = True
    return _CLOSED_FORMS


def closed_form(name: str) -> ClosedForm | None:
    """The closed form registered as ``name``, or None: a reader that does not know a closed
    form leaves its comparison out, as it would any other it cannot make."""
    return _registered().get(name)


def known() -> tuple[str, ...]:
    """The names of the registered closed forms."""
    return tuple(_registered())


@dataclass(frozen=True)
class Comparison:
    """One reference of a run that applies: its ``field`` against the closed form's ``quantity``."""

    name: str  # the error's name (``tension_error``)
    field: str  # the recorded field compared
    unit: str  # the field's unit, as described ('' where none is)
    closed_form_name: str
    closed_form: ClosedForm
    quantity: str
    values: Mapping[str, float]  # the closed form's inputs, by its names

    def exact(self, t: np.ndarray) -> np.ndarray:
        """The closed form's value of the compared quantity at the times ``t``."""
        return np.asarray(self.closed_form.solution(self.quantity, t, self.values), dtype=float)


def comparisons(recording) -> list[Comparison]:
    """The references of ``recording``'s description that apply to it: a closed form that is
    registered, gives the quantity, and whose premises hold for the run's parameters and
    initial state; none for a run without samples."""
    description = recording.model_description
    if description is None or recording.data.empty:
        return []
    found = []
    for reference in description.references:
        solution = closed_form(reference.closed_form)
        if solution is None or reference.quantity not in solution.quantities:
            continue
        values = _inputs(recording, reference.inputs, solution)
        if values is not None and solution.applies(values):
            found.append(Comparison(reference.name, reference.field, description.units.get(reference.field, ""),
                                    reference.closed_form, solution, reference.quantity, values))
    return found


def _inputs(recording, renamed: Mapping[str, str], solution: ClosedForm) -> dict[str, float] | None:
    """The closed form's inputs from the run (each under the model's name for it: ``renamed``,
    else its own), or None where one is missing or not a finite number."""
    values = {}
    for name in (*solution.parameters, *solution.initial):
        ours = renamed.get(name, name)
        text = recording.parameters.get(ours) if name in solution.parameters else \
            recording.metadata.get(f"initial.{ours}")
        try:
            value = float(text)
        except (TypeError, ValueError):
            return None
        if not math.isfinite(value):
            return None
        values[name] = value
    return values


__all__ = ["ClosedForm", "Comparison", "comparisons", "register", "closed_form", "known"]
