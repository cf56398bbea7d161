"""Residuals and extras recomputed from recorded states, with the formulas the recording's
model description gives (``analyze.description``), evaluated by the analysis side's own
evaluator (``analyze.expressions``): a check of the simulator's channels, not a copy of them.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from analyze.expressions import Expression
from analyze.recordings import Recording


def evaluate(recording: Recording, expression: Expression, rows: slice = slice(None)) -> np.ndarray:
    """``expression`` over the recording's ``rows``: a float array, one value per sample."""
    data = recording.column_arrays()  # only the columns it names are sliced: a copy of every row would cost them all
    columns = {name: data[name][rows] for name in expression.names if name in data}
    return evaluate_columns(expression, columns, recording.parameters, len(range(*rows.indices(len(recording.data)))))


def evaluate_columns(expression: Expression, columns: Mapping[str, np.ndarray], parameters: Mapping[str, float],
                     size: int) -> np.ndarray:
    """``expression`` over ``columns`` (name -> array of ``size`` samples) and ``parameters``."""
    values = {name: columns[name] for name in expression.names if name in columns}
    values |= {name: parameters[name] for name in expression.names - values.keys() if name in parameters}
    return expression.evaluate(values, size=size)


def recomputed_residuals(recording: Recording, rows: slice = slice(None)) -> pd.DataFrame:
    """Every residual and extra channel the description gives a formula for (``energy``,
    not its drift), recomputed over the recording's ``rows`` from its states and parameters."""
    formulas = recording.description.recomputed
    return pd.DataFrame(recomputed_columns(recording, rows), columns=list(formulas))


def recomputed_columns(recording: Recording, rows: slice = slice(None)) -> dict[str, np.ndarray]:
    """``recomputed_residuals`` as name -> array, without a frame (what ``measure`` uses, block by block)."""
    return {name: evaluate(recording, expression, rows) for name, expression in recording.description.recomputed.items()}
