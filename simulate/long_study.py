"""``simulate study --long``: the conservative models over 10^4 s under every formulation
at matched cost, to see which one wins at which horizon.

"Matched cost" is the same number of force evaluations per simulated second for every
formulation: RATTLE's and Lagrange-d'Alembert's at their default step (2 per step of 0.01 s)
sets the budget; a fixed-step formulation gets the step that spends it, an adaptive one
the tolerance that does, found from short probe runs (the evaluations of an adaptive run
grow as a power of 1/rtol, so two probes and a power law between them land close, and a
third corrects). atol follows rtol as in the study. The fast backends are used where they
exist (cyrk for the explicit formulations, numba for the fixed-step ones).
"""

from __future__ import annotations

import math

from simulate.formulations import FORMULATIONS
from simulate.models import get_model
from simulate.run import RTOL_RANGE, Run, simulate
from simulate.study import ATOL_PER_RTOL

LONG_MODELS = ("pendulum", "double-pendulum", "knife-edge")  # conservative: an energy to keep
LONG_DURATION = 1e4
EVALUATIONS_PER_SECOND = 200.0  # 2 force evaluations per 0.01 s step
PROBE_FRACTION = 0.01  # probe runs cover 1% of the horizon
PROBE_RTOLS = (1e-6, 1e-9)
LEFT_OUT = ("velocity-naive",)  # fails at its first evaluation: nothing to compare over time


def _backend(formulation: str) -> str | None:
    cls = FORMULATIONS[formulation]
    if cls.kind == "step":
        return "numba" if _have("numba") else "python"
    if cls.kind == "ode" and not cls.corrects_state:
        return "cyrk" if _have("cyrk") else None
    return None  # scipy (projection) and ida: the defaults


def _have(module: str) -> bool:
    import importlib.util
    return importlib.util.find_spec(module) is not None


def matched_rtol(model: str, formulation: str, rate: float, probe_duration: float) -> float:
    """The rtol at which ``formulation`` spends about ``rate`` force evaluations per second."""
    target = rate * probe_duration

    def evaluations(rtol):
        run = Run(model=model, formulation=formulation, rtol=rtol, atol=rtol * ATOL_PER_RTOL,
                  duration=probe_duration, sample_dt=probe_duration, backend=_backend(formulation))
        return max(simulate(run).stats.get("nfev", 0), 1)

    (r1, r2) = PROBE_RTOLS
    n1, n2 = evaluations(r1), evaluations(r2)
    for _ in range(2):  # nfev = c rtol^-e through the two latest probes, solved for the target
        exponent = math.log(n2 / n1) / math.log(r1 / r2) if n1 != n2 else 0.2
        exponent = min(max(exponent, 0.05), 2.0)
        guess = r2 * (n2 / target) ** (1 / exponent)
        guess = min(max(guess, RTOL_RANGE[0]), RTOL_RANGE[1])
        r1, n1, r2, n2 = r2, n2, guess, evaluations(guess)
    return float(f"{r2:.3g}")


def long_study_runs(duration: float = LONG_DURATION, rate: float = EVALUATIONS_PER_SECOND,
                    models=LONG_MODELS) -> list[tuple[Run, str]]:
    """(run, file name) of the long study: every formulation that applies to each model."""
    runs = []
    for name in models:
        model = get_model(name)
        for formulation, cls in FORMULATIONS.items():
            if formulation in LEFT_OUT or cls.refusal(model):
                continue
            sample_dt = duration / 10_000  # 10,001 samples a run: every curve, never 10^6 rows
            if cls.kind == "step":
                run = Run(model=name, formulation=formulation, formulation_options={"step": 2.0 / rate},
                          duration=duration, sample_dt=sample_dt, backend=_backend(formulation))
            else:
                rtol = matched_rtol(name, formulation, rate, duration * PROBE_FRACTION)
                run = Run(model=name, formulation=formulation, rtol=rtol, atol=rtol * ATOL_PER_RTOL,
                          duration=duration, sample_dt=sample_dt, backend=_backend(formulation))
            runs.append((run, f"long_{run.default_filename()}"))
    return runs
