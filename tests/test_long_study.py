"""The long study's runs: every formulation that applies to each conservative model, at
matched cost (the same force evaluations per simulated second), on the fast backends."""

import pytest

from simulate import simulate
from simulate.long_study import EVALUATIONS_PER_SECOND, LONG_MODELS, long_study_runs


@pytest.mark.slow
def test_every_formulation_spends_about_the_same_evaluations():
    runs = long_study_runs(duration=200.0)
    seen = {(run.model, run.formulation) for run, _ in runs}
    assert {model for model, _ in seen} == set(LONG_MODELS)
    assert ("pendulum", "rattle") in seen and ("knife-edge", "lagrange-dalembert") in seen
    assert ("knife-edge", "ggl") not in seen and not any(f == "velocity-naive" for _, f in seen)
    for run, filename in runs:
        outcome = simulate(run)
        assert outcome.status == "ok", (filename, outcome.reason)
        rate = outcome.stats["nfev"] / run.duration
        # matched on probes over a part of the horizon: IDA on the chaotic double pendulum
        # strays most (2.4x measured), the others stay within 2x
        assert EVALUATIONS_PER_SECOND / 3 <= rate <= 3 * EVALUATIONS_PER_SECOND, (filename, rate)


def test_duration_goes_with_long(cli, tmp_path):
    done = cli("simulate", "study", "--duration", "10", "--out", str(tmp_path / "s"))
    assert done.returncode == 2 and "--duration goes with --long" in done.stderr
    assert not (tmp_path / "s").exists()


def test_each_kind_of_formulation_runs_on_its_fast_backend():
    """What the fast backends take, where they are installed (driftlab[fast], as in the dev setup)."""
    import importlib.util

    from simulate.long_study import _backend

    if importlib.util.find_spec("CyRK") is None or importlib.util.find_spec("numba") is None:
        pytest.skip("needs driftlab[fast]")
    assert _backend("acceleration") == _backend("baumgarte") == _backend("projection") == "cyrk"
    assert _backend("rattle") == _backend("lagrange-dalembert") == "numba"
    assert _backend("ggl") == _backend("velocity") == "ida-numba"


def test_without_numba_the_daes_run_on_ida(monkeypatch):
    import importlib.util

    from simulate import long_study

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "numba" else real(name, *a))
    assert long_study._backend("ggl") is None and long_study._backend("velocity") is None  # ida, the default
    assert long_study._backend("rattle") == "python" and long_study._backend("projection") is None  # scipy
