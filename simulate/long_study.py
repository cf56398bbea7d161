"""``simulate study --long``: the conservative models over 10^4 s under every formulation
at matched cost, to see which one wins at which horizon.

"Matched cost" is the same number of force evaluations per simulated second for every
formulation: RATTLE's and Lagrange-d'Alembert's at their default step (2 per step of 0.01 s)
sets the budget; a fixed-step formulation gets the step that spends it, an adaptive one
the tolerance that does, found by bisection over short probe runs. atol follows rtol as in the study. The fast backends are used where they
run (a compiled backend that takes the formulation: cyrk for the explicit formulations,
projection included, numba for the fixed-step ones, ida-numba for the DAEs).
"""

from __future__ import annotations

import math

from simulate.formulations import FORMULATIONS
from simulate.models import get_model
from simulate.run import ATOL_PER_RTOL, Run, simulate

LONG_MODELS = ("pendulum", "double-pendulum", "knife-edge")  # conservative: an energy to keep
LONG_DURATION = 1e4
EVALUATIONS_PER_SECOND = 200.0  # 2 force evaluations per 0.01 s step
PROBE_FRACTION, PROBE_MIN = 0.01, 20.0  # probe runs cover 1% of the horizon, at least 20 s
PROBE_RANGE = (1e-12, 1e-3)  # the tolerances searched
PROBES = 7  # bisection steps: the rtol found to within a factor of 10^(9/2^7) = 1.2
LEFT_OUT = ("velocity-naive",)  # fails at its first evaluation: nothing to compare over time


def _backend(formulation: str) -> str:
    """The fastest backend that takes the formulation (``backends.fastest_backend``)."""
    from simulate.backends import fastest_backend

    return fastest_backend(FORMULATIONS[formulation])


def matched_rtol(model: str, formulation: str, rate: float, probe_duration: float) -> float:
    """The rtol at which ``formulation`` spends about ``rate`` force evaluations per second:
    bisection on log(rtol) over short probe runs (an adaptive run's evaluations fall as its
    tolerance grows), the probe closest to the target kept."""
    target = rate * probe_duration

    def evaluations(rtol):
        run = Run(model=model, formulation=formulation, rtol=rtol, atol=rtol * ATOL_PER_RTOL,
                  duration=probe_duration, sample_dt=probe_duration, backend=_backend(formulation))
        outcome = simulate(run)
        return outcome.stats.get("nfev", 0) if outcome.status == "ok" else math.inf

    low, high = math.log10(PROBE_RANGE[0]), math.log10(PROBE_RANGE[1])  # spends too much, too little
    probes = {}
    for _ in range(PROBES):
        middle = (low + high) / 2
        probes[middle] = evaluations(10.0**middle)
        if probes[middle] > target:
            low = middle
        else:
            high = middle
    best = min(probes, key=lambda e: abs(math.log(max(probes[e], 1) / target)))
    return float(f"{10.0**best:.3g}")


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
                rtol = matched_rtol(name, formulation, rate, min(duration, max(PROBE_MIN, duration * PROBE_FRACTION)))
                run = Run(model=name, formulation=formulation, rtol=rtol, atol=rtol * ATOL_PER_RTOL,
                          duration=duration, sample_dt=sample_dt, backend=_backend(formulation))
            runs.append((run, f"long_{run.default_filename()}"))
    return runs
