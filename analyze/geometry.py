"""A recorded model's drawing, evaluated: where each described point is over samples, each
arrow's vector, the mechanism's size, the arrow scale and the extent. The one reader of the
description's geometry (``analyze.description.Geometry``), shared by ``analyze replay``
(Rerun) and ``simulate --scene`` (Foxglove, ``simulate/scene.py``); numpy only.

Positions are in a right-handed world frame with "up" up: a planar mechanism is (x, y) with
y up (a y-down description's y negated), a spatial one (x, y, z) with z up as described.
``dimensions=3`` lifts a planar one into space at z = 0 (Foxglove's 3D scene, or a 3D view
shared with spatial runs of the same mechanism). Each renderer turns these into its own
axes (Rerun's 2D view draws y downwards).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from analyze.description import Description
from analyze.expressions import Expression

ARROW_FRACTION = 0.5  # a typical force's arrow is this fraction of the mechanism's size long
OVERVIEW_SAMPLES = 100_000  # samples at a time for a run's extent and typical force


def _values(columns: Mapping[str, np.ndarray], parameters: Mapping[str, float], formulas: Sequence[Expression]):
    names = set().union(*(e.names for e in formulas))
    values = {name: columns[name] for name in names if name in columns}
    return values | {name: parameters[name] for name in names - values.keys() if name in parameters}


def world(description: Description, formulas: Sequence[Expression], columns: Mapping[str, np.ndarray],
          parameters: Mapping[str, float], n: int, dimensions: int | None = None) -> np.ndarray:
    """A point's (or an arrow's) formulas over ``n`` samples in the world frame: (n, d)."""
    values = _values(columns, parameters, formulas)
    out = np.column_stack([e.evaluate(values, size=n) for e in formulas]) if n else np.empty((0, len(formulas)))
    geometry = description.geometry
    if geometry.dimensions == 2 and geometry.y_down:
        out[:, 1] = -out[:, 1]
    if dimensions == 3 and out.shape[1] == 2:
        out = np.column_stack([out, np.zeros(len(out))])
    return out


def positions(description: Description, columns: Mapping[str, np.ndarray], parameters: Mapping[str, float],
              n: int, dimensions: int | None = None) -> dict[str, np.ndarray]:
    """Every point over ``n`` samples, (n, d) each; a fixed point (its formulas name no field) is
    evaluated once and broadcast."""
    geometry = description.geometry
    found = {}
    for name, formulas in geometry.points.items():
        if geometry.fixed(name):
            found[name] = np.broadcast_to(world(description, formulas, {}, parameters, 1, dimensions),
                                          (n, dimensions or geometry.dimensions))
        else:
            found[name] = world(description, formulas, columns, parameters, n, dimensions)
    return found


def vectors(description: Description, columns: Mapping[str, np.ndarray], parameters: Mapping[str, float],
            n: int, dimensions: int | None = None) -> dict[str, np.ndarray]:
    """Every arrow's vector over ``n`` samples, in force units, (n, d) each."""
    return {arrow.name: world(description, arrow.vector, columns, parameters, n, dimensions)
            for arrow in description.geometry.arrows}


def mechanism_size(description: Description, parameters: Mapping[str, float], data: Mapping[str, np.ndarray]) -> float:
    """The geometry's ``size`` (its median |size| over ``data``), 1 where it is not a positive number."""
    formula, n = description.geometry.size, len(data["t"]) if "t" in data else 0
    if n == 0 and formula.names - parameters.keys():
        return 1.0
    values = formula.evaluate(_values(data, parameters, [formula]), size=max(n, 1))
    size = float(np.median(np.abs(values)))
    return size if np.isfinite(size) and size > 0 else 1.0


def typical_force(description: Description, parameters: Mapping[str, float], data: Mapping[str, np.ndarray]) -> float:
    """The 95th percentile of a run's arrow magnitudes in force units (0 without samples), over
    at most OVERVIEW_SAMPLES evenly spread samples: it sets a drawing scale, not a result."""
    every = max(1, len(data["t"]) // OVERVIEW_SAMPLES)
    data = {name: np.asarray(values)[::every] for name, values in data.items()}
    n = len(data["t"])
    forces = [np.linalg.norm(v, axis=1) for v in vectors(description, data, parameters, n).values()]
    forces = np.concatenate(forces) if forces else np.empty(0)
    forces = forces[np.isfinite(forces)]
    return float(np.percentile(forces, 95)) if forces.size else 0.0


def arrow_scale(size: float, typical: float) -> float:
    """Length of arrow per unit of force: a ``typical`` force (``typical_force``; the largest
    of a model's runs, so that their arrows compare) is drawn ARROW_FRACTION of the
    mechanism's ``size`` long."""
    return ARROW_FRACTION * size / (typical if np.isfinite(typical) and typical > 0 else 1.0)


def extent(description: Description, parameters: Mapping[str, float], data: Mapping[str, np.ndarray],
           dimensions: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) corners of every drawn point's finite positions over a run (and the origin),
    in the world frame, a block of samples at a time: what it allocates stays a block's size."""
    d = dimensions or description.geometry.dimensions
    low, high = np.zeros(d), np.zeros(d)
    total = len(data["t"])
    for start in range(0, max(total, 1), OVERVIEW_SAMPLES):
        block = {name: np.asarray(values)[start:start + OVERVIEW_SAMPLES] for name, values in data.items()}
        for xyz in positions(description, block, parameters, len(block["t"]), dimensions).values():
            finite = np.where(np.isfinite(xyz), xyz, np.nan)
            with np.errstate(invalid="ignore"):
                low = np.fmin(low, np.nanmin(finite, axis=0, initial=np.inf))
                high = np.fmax(high, np.nanmax(finite, axis=0, initial=-np.inf))
    return low, high


__all__ = ["world", "positions", "vectors", "mechanism_size", "typical_force", "arrow_scale", "extent",
           "ARROW_FRACTION"]
