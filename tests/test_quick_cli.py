"""``simulate --help`` loads none of the heavy packages: they are imported where a command
needs them (the time it takes is measured by benchmarks/cli.py, not here)."""

import subprocess
import sys

import pytest

HEAVY = ("scipy", "numba", "rerun", "pandas", "matplotlib", "dask", "sympy", "CyRK", "sksundae", "mcap", "tqdm")


def _imported_by(argv: list[str]) -> set[str]:
    script = ("import sys\nfrom simulate import cli\ntry:\n    cli.main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
              "print(' '.join(sorted({name.split('.')[0] for name in sys.modules})))")
    done = subprocess.run([sys.executable, "-c", script, *argv], capture_output=True, text=True, check=True)
    return set(done.stdout.split("\n")[-2].split())


def test_help_imports_no_heavy_package():
    imported = _imported_by(["--help"])
    assert "simulate" in imported and "numpy" in imported  # the check itself sees imports
    assert imported.isdisjoint(HEAVY), imported & set(HEAVY)


def test_a_models_help_imports_no_heavy_package_either():
    assert _imported_by(["pendulum", "--help"]).isdisjoint(HEAVY)


def test_a_run_imports_what_it_needs(tmp_path):
    imported = _imported_by(["pendulum", "--duration", "0.1", "--backend", "scipy", "--out", str(tmp_path / "r.mcap")])
    assert {"scipy", "mcap", "tqdm"} <= imported and imported.isdisjoint({"numba", "CyRK", "pandas", "matplotlib"})


def test_a_compiled_run_loads_neither_numba_nor_scipy(tmp_path):
    """A cyrk run of acceleration compiles its right-hand side with llvmlite
    (simulate.kernels.llvm) and reaches CyRK's solver through ctypes, so neither numba nor
    CyRK's package (which imports numba) nor scipy loads; velocity-naive's least squares
    is compiled by numba."""
    pytest.importorskip("CyRK")
    run = ["pendulum", "--duration", "0.1", "--out"]  # the default backend where CyRK is installed: cyrk
    imported = _imported_by([*run, str(tmp_path / "r.mcap")])
    assert "llvmlite" in imported and imported.isdisjoint({"numba", "CyRK", "scipy"}), imported
    naive = _imported_by([*run, str(tmp_path / "naive.mcap"), "--formulation", "velocity-naive", "--backend", "cyrk"])
    assert "numba" in naive and "CyRK" not in naive and (tmp_path / "naive.mcap").exists()


def test_analyze_summary_imports_no_plotting_and_no_statistics_package(tmp_path):
    """``analyze summary`` and ``check`` draw nothing: matplotlib loads for ``report`` only;
    scipy.stats not at all (its import alone cost each command seconds)."""
    path = tmp_path / "r.mcap"
    _imported_by(["pendulum", "--duration", "0.5", "--out", str(path)])
    script = ("import sys\nfrom analyze import cli\ntry:\n    cli.main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
              "print(' '.join(sorted(sys.modules)))")
    done = subprocess.run([sys.executable, "-c", script, "summary", str(path)], capture_output=True, text=True,
                          check=True)
    imported = set(done.stdout.split("\n")[-2].split())
    assert "pandas" in imported and "analyze.drift" in imported  # the summary was made
    assert not {name for name in imported if name.split(".")[0] == "matplotlib" or name.startswith("scipy.stats")}
