"""``simulate study --side-by-side MODEL.xml --models DECLARATION.py``: MuJoCo and driftlab's
formulations on one mechanism, recorded into one folder for one report (docs/mujoco.md, "Side by
side with driftlab").

MuJoCo runs the MJCF file under each of its integrators, over a ladder of timesteps, at the
file's own ``solref`` and at a stiff one; driftlab runs the declaration (which must declare
the MJCF model's name as its ``mechanism``) under acceleration, Baumgarte, projection and GGL
over a tolerance ladder and RATTLE over the same timesteps as MuJoCo. Every run covers the
same horizon from the same state, so ``analyze report`` puts them in one section and draws
them against one time axis and on one work-precision figure.
"""

from __future__ import annotations

from pathlib import Path

from simulate.errors import UsageError
from simulate.formulations import FORMULATIONS
from simulate.models import distinct_models, get_model
from simulate.run import ATOL_PER_RTOL, Run

SIDE_BY_SIDE_DIR = "recordings/side-by-side"
DURATION = 10.0  # s: the horizon over which issue 22 measured MuJoCo's loop opening
MUJOCO_INTEGRATORS = ("Euler", "RK4", "implicitfast")
TIMESTEPS = (1e-3, 5e-4, 2.5e-4)  # MuJoCo's and RATTLE's; the MJCF file's own is 1 ms
# MuJoCo clamps a solref time constant below 2 timesteps to 2 timesteps (its refsafe flag):
# the stiff one is the stiffest every timestep of the ladder takes as given
STIFF_SOLREF = (2 * max(TIMESTEPS), 1.0)
FORMULATIONS_RTOL = ("acceleration", "baumgarte", "projection", "ggl")
RTOL_LADDER = (1e-4, 1e-6, 1e-8)
FIXED_STEP = ("rattle",)


def mujoco_runs(xml: Path, duration: float) -> list[tuple[dict, str]]:
    """(settings, file name) of every MuJoCo run: integrator, timestep, solref (None: the file's)."""
    runs = []
    for integrator in MUJOCO_INTEGRATORS:
        for timestep in TIMESTEPS:
            for solref in (None, STIFF_SOLREF):
                label = "file" if solref is None else f"{solref[0]:g}-{solref[1]:g}"
                name = f"mujoco_{xml.stem}_{integrator}_dt{timestep:g}_solref-{label}.mcap"
                runs.append(({"integrator": integrator, "timestep": timestep, "solref": solref,
                              "duration": duration}, name))
    return runs


def driftlab_runs(models: list[str], duration: float) -> list[tuple[Run, str]]:
    """(run, file name) of driftlab's formulations on each declaration."""
    runs = []
    distinct_models(models, "--models")  # two of one name would write the same files
    for name in models:
        for formulation in FORMULATIONS_RTOL:
            for rtol in RTOL_LADDER:
                run = Run(model=name, formulation=formulation, rtol=rtol, atol=rtol * ATOL_PER_RTOL, duration=duration)
                runs.append((run, run.base_filename()))
        for formulation in FIXED_STEP:
            for step in TIMESTEPS:
                run = Run(model=name, formulation=formulation, formulation_options={"step": step}, duration=duration)
                runs.append((run, run.base_filename()))
    for run, _ in runs:  # a declaration the formulations cannot run (no position constraint) is refused whole
        refused = FORMULATIONS[run.formulation].refusal(get_model(run.model))
        if refused:
            raise UsageError(f"--side-by-side: {run.model}: {refused}")
    return runs


def check_mechanism(xml: Path, models: list[str]) -> str:
    """The mechanism of the MJCF model (its name), after checking that every declaration in
    ``models`` declares it: otherwise the report could not put their runs side by side."""
    from simulate.mujoco import Layout, load_model

    mechanism = Layout(load_model(xml)).mechanism
    for name in models:
        declared = (get_model(name).description or {}).get("mechanism")
        if declared != mechanism:
            raise UsageError(f"--side-by-side {xml}: the model {name!r} declares the mechanism {declared!r}, not "
                             f"{mechanism!r} (the MJCF model's name): declare Mechanism(..., mechanism={mechanism!r})")
    return mechanism


def record_mujoco(xml: Path, settings: dict, path: Path):
    """One MuJoCo run of the side-by-side study; its closed recorder."""
    from simulate.mujoco import INTEGRATORS, import_mujoco, load_model, record_steps

    mujoco = import_mujoco()
    model = load_model(xml)
    model.opt.integrator = int(getattr(mujoco.mjtIntegrator, INTEGRATORS[settings["integrator"]]))
    model.opt.timestep = settings["timestep"]
    if settings["solref"] is not None:
        model.eq_solref[:] = settings["solref"]  # every equality: the recording's metadata says which it was
    return record_steps(model, path, settings["duration"])


__all__ = ["check_mechanism", "driftlab_runs", "mujoco_runs", "record_mujoco"]
