"""The long study's runs: every formulation that applies to each conservative model, at
matched cost (the same force evaluations per simulated second), on the fast backends. The
whole study, its evaluation counts and its report are tested in tests/test_report_long.py."""

import pytest


def test_duration_goes_with_long(cli, tmp_path):
    done = cli("simulate", "study", "--duration", "10", "--out", str(tmp_path / "s"))
    assert done.returncode == 2 and "--duration goes with --long" in done.stderr
    assert not (tmp_path / "s").exists()


def test_each_kind_of_formulation_runs_on_its_fast_backend():
    """What the fast backends take, where they are installed (CyRK, numba: dependencies where wheels exist)."""
    import importlib.util

    from simulate.long_study import _backend

    if importlib.util.find_spec("CyRK") is None or importlib.util.find_spec("numba") is None:
        pytest.skip("needs CyRK and numba")
    assert _backend("acceleration") == _backend("baumgarte") == _backend("projection") == "cyrk"
    assert _backend("rattle") == _backend("lagrange-dalembert") == "numba"
    assert _backend("ggl") == _backend("velocity") == "ida-numba"


def test_the_study_chooses_its_backends_by_the_long_studys_rule():
    """``simulate study`` and ``--long`` choose by one rule (``backends.fastest_backend``): the
    same backends, but velocity-naive's, which the long study leaves out and the study keeps on
    scipy (llvmlite does not translate it, and numba's compile outlasts the study's runs of it)."""
    import importlib.util

    from simulate.long_study import _backend
    from simulate.study import study_runs

    if importlib.util.find_spec("CyRK") is None or importlib.util.find_spec("numba") is None:
        pytest.skip("needs CyRK and numba")
    chosen = {run.formulation: run.backend for run, _ in study_runs(["pendulum"])}
    assert chosen.pop("velocity-naive") == "scipy"
    assert chosen == {formulation: _backend(formulation) for formulation in chosen}
    assert set(chosen.values()) == {"cyrk", "ida-numba", "numba"}


def test_without_numba_the_daes_run_on_ida(monkeypatch):
    import importlib.util

    from simulate import long_study

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "numba" else real(name, *a))
    assert long_study._backend("ggl") == long_study._backend("velocity") == "ida"  # the references
    assert long_study._backend("rattle") == "python" and long_study._backend("projection") == "scipy"
