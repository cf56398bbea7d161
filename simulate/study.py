"""The default study: every model (every built-in one unless told) under every formulation
over a tolerance ladder, on long horizons, so that drift has time to show."""

from __future__ import annotations

from simulate.formulations import FORMULATIONS
from simulate.models import MODELS, get_model
from simulate.run import Run

STUDY_DIR = "recordings"
RTOL_LADDER = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
ATOL_PER_RTOL = 1e-3  # the source's own ratio (ode45 defaults 1e-3/1e-6; the vehicle 1e-5/1e-8)
# simulated time per model (default: the model's own default duration)
HORIZONS = {
    "pendulum": 100.0,  # about 50 periods
    "vehicle": 120.0,  # the source's drive
}


# every adaptive formulation with its defaults, and the source's failed attempt carried on as
# MATLAB does; the fixed-step ones (no tolerance to ladder) once each, at their default step
VARIANTS = [(name, {}) for name, cls in FORMULATIONS.items() if cls.kind != "step"] + [
    ("velocity-naive", {"on_singular": "lstsq"})]
FIXED_STEP = [name for name, cls in FORMULATIONS.items() if cls.kind == "step"]
DIAGNOSED_ONLY = ("velocity-naive", {})  # stops at its first evaluation: one run shows the diagnosis


def study_runs(models: list[str] | None = None) -> list[tuple[Run, str]]:
    """The study's runs over ``models`` (names or model files; default every built-in)."""
    runs = []
    for model_name in models or list(MODELS):
        model = get_model(model_name)
        duration = HORIZONS.get(model.name, model.default_duration)
        for formulation, options in VARIANTS:
            if FORMULATIONS[formulation].refusal(model):
                continue
            for rtol in RTOL_LADDER[:1] if (formulation, options) == DIAGNOSED_ONLY else RTOL_LADDER:
                run = Run(model=model_name, formulation=formulation, formulation_options=options, rtol=rtol,
                          atol=rtol * ATOL_PER_RTOL, duration=duration)
                runs.append((run, run.default_filename()))
        for formulation in FIXED_STEP:
            if not FORMULATIONS[formulation].refusal(model):
                run = Run(model=model_name, formulation=formulation, duration=duration)
                runs.append((run, run.default_filename()))
    return runs
