"""One row per run: what it was, whether it finished, what it cost, how far it drifted."""

from __future__ import annotations

import numpy as np
import pandas as pd

from analyze.recordings import Recording
from analyze.residuals import recomputed_residuals


def summarize(recordings: list[Recording]) -> pd.DataFrame:
    rows = []
    for rec in recordings:
        options = " ".join(f"{key[len('option.'):]}={value}" for key, value in sorted(rec.metadata.items())
                           if key.startswith("option."))
        row = {"file": rec.path.name, "model": rec.model, "formulation": rec.formulation, "options": options,
               "method": rec.metadata.get("method", ""), "rtol": float(rec.metadata.get("rtol", "nan")),
               "status": rec.status, "samples": len(rec.data),
               "steps": rec.stats.get("steps", np.nan), "nfev": rec.stats.get("nfev", np.nan)}
        if len(rec.data):
            for name, values in recomputed_residuals(rec).items():
                if name == "energy":
                    row["max |energy drift|"] = float(np.max(np.abs(values - values[0])))
                else:
                    row[f"max |{name}|"] = float(np.max(np.abs(values)))
        rows.append(row)
    return pd.DataFrame(rows)
