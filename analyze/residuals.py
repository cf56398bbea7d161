"""Constraint residuals recomputed from recorded states, with formulas of their own.

This is a second, independent statement of each model's constraints (from the equations
in docs/models.md, not from the simulator's code): it checks the simulator instead of
trusting the residual channels it recorded.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from analyze.recordings import Recording


def pendulum_residuals(data: pd.DataFrame, length: float, mass: float, g: float) -> pd.DataFrame:
    x, y, vx, vy = (data[c].to_numpy() for c in ("x", "y", "vx", "vy"))
    return pd.DataFrame({
        "position_residual": x**2 + y**2 - length**2,  # on the circle of radius l
        "velocity_residual": x * vx + y * vy,  # no radial velocity
        "energy": 0.5 * mass * (vx**2 + vy**2) - mass * g * y,  # y points down
    })


def wheel_axle_residuals(data: pd.DataFrame, wheelbase: float) -> pd.DataFrame:
    """Velocity of each wheel along its own axle (zero when it does not skid)."""
    theta, vx, vy, omega, alpha = (data[c].to_numpy() for c in ("theta", "vx", "vy", "omega", "alpha"))
    half = wheelbase / 2
    return pd.DataFrame({
        "rear_axle_residual": np.sin(theta) * vx + np.cos(theta) * vy + half * omega,
        "front_axle_residual": np.sin(theta + alpha) * vx + np.cos(theta + alpha) * vy - half * np.cos(alpha) * omega,
    })


def recomputed_residuals(recording: Recording, rows: slice = slice(None)) -> pd.DataFrame:
    """The residual columns of a recording (of its ``rows``), recomputed from its states and
    parameters."""
    prm, data = recording.parameters, recording.data.iloc[rows]
    if recording.model == "pendulum":
        return pendulum_residuals(data, prm["length"], prm["mass"], prm["g"])
    if recording.model == "vehicle":
        return wheel_axle_residuals(data, prm["wheelbase"])
    raise ValueError(f"{recording.path}: no residual formulas for model {recording.model!r}")
