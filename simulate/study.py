"""The default study: every model (every built-in one unless told) under every formulation
over a tolerance ladder, on long horizons, so that drift has time to show.

The study has a folder of its own (``recordings/study/``), which each study replaces as a
whole: it is recorded into a temporary folder beside it and swapped in when every run is
done, so an interrupted study leaves the previous one as it was, and failed runs of an
earlier study never linger."""

from __future__ import annotations

import os
import shutil
from contextlib import contextmanager
from pathlib import Path

from analyze.locked_files import FOLDER_LOCK, create_locked_folder, remove_stale_temporary_folders
from simulate.errors import UsageError
from simulate.formulations import FORMULATIONS
from simulate.models import MODELS, distinct_models
from simulate.run import Run

RECORDINGS_DIR = "recordings"  # where single runs go by default
STUDY_DIR = f"{RECORDINGS_DIR}/study"
LONG_STUDY_DIR = f"{RECORDINGS_DIR}/long-study"  # simulate study --long (simulate/long_study.py)
MARKER = ".driftlab-study"  # marks a folder that a study made, and so may replace
RTOL_LADDER = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
# simulated time per model (default: the model's own default duration)
HORIZONS = {
    "pendulum": 100.0,  # about 50 periods
    "vehicle": 120.0,  # the source's drive
    # the spatial models are the study's dearest per simulated second (IDA on four Euler
    # parameters, a rigid body's forces): a few nutations, a few wobbles show the drift
    "heavy-top": 2.0,
    "rolling-disc": 2.0,
}


# every adaptive formulation with its defaults, and the source's failed attempt carried on as
# MATLAB does; the fixed-step ones (no tolerance to ladder) once each, at their default step
VARIANTS = [(name, {}) for name, cls in FORMULATIONS.items() if cls.kind != "step"] + [
    ("velocity-naive", {"on_singular": "lstsq"})]
FIXED_STEP = [name for name, cls in FORMULATIONS.items() if cls.kind == "step"]
DIAGNOSED_ONLY = ("velocity-naive", {})  # stops at its first evaluation: one run shows the diagnosis


def study_runs(models: list[str] | None = None) -> list[tuple[Run, str]]:
    """The study's runs over ``models`` (names or model files; default every built-in), each
    with its file name (``Run.base_filename``: every run of the study has its model's horizon,
    so the folder needs no ``_duration=``); atol follows rtol."""
    from simulate.backends import fastest_backend  # the long study's rule too: one rule, from the registry

    runs = []
    names = models or list(MODELS)
    for model_name, model in zip(names, distinct_models(names, "--models")):
        duration = HORIZONS.get(model.name, model.default_duration)
        backends = {name: fastest_backend(cls, model) for name, cls in FORMULATIONS.items()}
        for formulation, options in VARIANTS:
            if FORMULATIONS[formulation].refusal(model):
                continue
            for rtol in RTOL_LADDER[:1] if (formulation, options) == DIAGNOSED_ONLY else RTOL_LADDER:
                run = Run(model=model_name, formulation=formulation, formulation_options=options, rtol=rtol,
                          duration=duration, backend=backends[formulation])
                runs.append((run, run.base_filename()))
        for formulation in FIXED_STEP:
            if not FORMULATIONS[formulation].refusal(model):
                run = Run(model=model_name, formulation=formulation, duration=duration, backend=backends[formulation])
                runs.append((run, run.base_filename()))
    return runs


@contextmanager
def replacing(out: str | Path):
    """A new, empty folder beside ``out`` to record a study into. When the ``with`` block
    ends normally it replaces ``out`` as a whole; when it ends by an exception it is removed
    and ``out`` is left as it was. Only a folder a study made (or an empty one) is replaced.
    The folder is locked while the study runs (``analyze.locked_files``), so that the next
    study removes what a killed one left beside ``out`` and never a live one's."""
    out = Path(out)
    _check_replaceable(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporary_folders(out)
        folder, lock = create_locked_folder(out)
    except OSError as error:
        raise UsageError(f"cannot create a folder beside {str(out)!r}: {error.strerror}") from None
    try:
        yield folder
        (folder / MARKER).write_text("made by `simulate study`, which replaces this folder as a whole\n")
        _swap_in(folder, out)
        (out / FOLDER_LOCK).unlink()  # only now: a temporary folder without it would be taken for a killed one's
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    finally:
        os.close(lock)


def _check_replaceable(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise UsageError(f"study output {str(out)!r} is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).exists():
        raise UsageError(f"study output {str(out)!r} holds files that no study made; the study replaces its "
                         "folder as a whole: choose a new or empty one")


def _swap_in(folder: Path, out: Path) -> None:
    """``folder`` takes the place of ``out``: two renames, so ``out`` is always a whole study
    (for the instant between them it is absent, and the old one is still beside it)."""
    if not out.exists():
        os.rename(folder, out)
        return
    old = out.with_name(f".{out.name}.{os.getpid()}.old")
    os.rename(out, old)
    os.rename(folder, out)
    shutil.rmtree(old, ignore_errors=True)
