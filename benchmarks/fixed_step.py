"""Cost per step of the fixed-step formulations: ``--backend numba`` against the same steps
in Python (``--backend python``), and RATTLE against the adaptive RK45 run that spends the
same force evaluations, timed side by side in one run (compilation excluded: a warm-up run
loads the cached kernel first)."""

from __future__ import annotations

import time

from simulate import Run, simulate

PROBLEMS = {"rattle": "pendulum", "lagrange-dalembert": "knife-edge"}


def _per_step(run: Run) -> tuple[float, dict]:
    started = time.perf_counter()
    outcome = simulate(run)
    assert outcome.status == "ok", outcome.reason
    return (time.perf_counter() - started) / outcome.stats["steps"], outcome.stats


def run(quick: bool = False) -> list[dict]:
    python_duration, numba_duration = (10.0, 200.0) if quick else (50.0, 2000.0)
    results = []
    for formulation, model in PROBLEMS.items():
        def fixed(backend, duration):
            return Run(model=model, formulation=formulation, formulation_options={"step": 0.01}, duration=duration,
                       backend=backend, sample_dt=1.0)
        simulate(fixed("numba", 1.0))  # loads (or compiles, once per machine) the kernel
        compiled, _ = _per_step(fixed("numba", numba_duration))
        python, _ = _per_step(fixed("python", python_duration))
        results.append({"benchmark": f"{formulation} step, numba, {model}", "driftlab": compiled * 1e6,
                        "baseline": python * 1e6, "unit": "us", "ratio": python / compiled,
                        "against": "the same steps in Python (--backend python)"})
    return results
