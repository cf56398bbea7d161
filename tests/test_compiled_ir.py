"""``simulate.kernels.llvm``: the right-hand side and rows compiled by llvmlite from the
model's generated functions, and CyRK's C API reached without importing CyRK.

Its right-hand sides are checked bit for bit against the Python formulations on every
built-in model in tests/test_compiled.py, and its rows in tests/test_block_rows.py; here:
what the translation does with the rest of what the builder prints (conditionals,
powers, atan2; a construct it does not know), its machine-code cache, and the C API."""

import ctypes
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("CyRK")  # a dependency where CyRK has wheels (x86-64 Linux: CI runs these)

from simulate import Run, simulate  # noqa: E402
from simulate.backends import cyrk_api, cyrk_backend  # noqa: E402
from simulate.errors import UsageError  # noqa: E402
from simulate.formulations import FORMULATIONS  # noqa: E402
from simulate.kernels import llvm, templates  # noqa: E402
from simulate.kernels.abi import control_block, kernel_args  # noqa: E402
from simulate.models import loader  # noqa: E402

RHS = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_double, ctypes.c_void_p, ctypes.c_void_p)


def _declaration(tmp_path, name: str, forces: str):
    """A pendulum on a cable whose forces are ``forces`` (sympy, of x, y, vx, vy, mass, g)."""
    path = tmp_path / f"{name}.py"
    path.write_text(textwrap.dedent(f'''\
        import sympy as sp
        from simulate.models.builder import Mechanism
        m = Mechanism("{name}", "a pendulum with odd forces")
        l = m.parameter("length", 1.0, "cable length", positive=True)
        mass = m.parameter("mass", 1.0, "mass", positive=True)
        g = m.parameter("g", 9.81, "gravity")
        x, vx = m.coordinate("x", "vx")
        y, vy = m.coordinate("y", "vy")
        m.mass_matrix(sp.diag(mass, mass))
        m.forces({forces})
        lam = m.holonomic("cable", (x**2 + y**2 - l**2) / 2, reaction="R")
        m.reaction("R", -lam * l)
        m.initial_state(x=0, y=l, vx=1, vy=0)
        m.run_defaults(duration=3.0, rtol=1e-10, atol=1e-12)
        m.draw(points={{"pivot": (0, 0), "mass": (x, y)}}, links=[("cable", "pivot", "mass")], size=l)
        MODEL = m
        '''))
    return loader.load(path)


def _rhs_mismatches(model, formulation_name: str, states: np.ndarray) -> int:
    options = {"omega": 3.5, "zeta": 0.7} if formulation_name == "baumgarte" else {}
    formulation = FORMULATIONS[formulation_name](model, model.parameter_vector({}), **options)
    kernel, control = RHS(llvm.rhs_address(model, formulation_name)), control_block()
    args = kernel_args(formulation, control)
    mismatches = 0
    for t, y in zip(np.linspace(0, 5, len(states)), states):
        y, dy = np.ascontiguousarray(y), np.empty(len(y))
        kernel(dy.ctypes.data, t, y.ctypes.data, args.ctypes.data)
        mismatches += int(np.sum(dy != formulation.rhs(t, y)))
    assert control[2] == len(states)  # each evaluation counted, as the backend's progress needs
    return mismatches


def test_conditionals_powers_and_atan2_are_python_bit_for_bit(tmp_path):
    # both branches of the conditional are taken (vx changes sign across the states), and
    # y**5 and (x*x)**(3/2) are libm's pow, as in Python
    model = _declaration(tmp_path, "odd-forces", "[sp.Piecewise((-vx, vx > 0), (-vy**5, True)), "
                                                 "mass * g + sp.atan2(vy, vx) * (x**2 + 0.1)**sp.Rational(3, 2)]")
    assert llvm.compiles(model, "acceleration")
    states = np.random.default_rng(3).normal(size=(40, 4))
    assert _rhs_mismatches(model, "acceleration", states) == 0
    assert _rhs_mismatches(model, "baumgarte", states) == 0


def test_a_model_it_cannot_translate_runs_compiled_by_numba(tmp_path):
    # max() is not among what the translation knows: the backend compiles that model
    # with numba, and the run takes scipy's steps as every compiled run does
    model = _declaration(tmp_path, "max-forces", "[-sp.Max(vx, 0), mass * g]")
    assert not llvm.compiles(model, "acceleration")
    formulation = FORMULATIONS["acceleration"](model, model.parameter_vector({}))
    assert cyrk_backend.compiler(formulation) is templates
    with pytest.raises(llvm.Untranslatable, match="max"):
        llvm.rhs_address(model, "acceleration")
    run = dict(model=str(tmp_path / "max-forces.py"), rtol=1e-10, atol=1e-12, duration=3.0)
    reference, fast = simulate(Run(backend="scipy", **run)), simulate(Run(backend="cyrk", **run))
    assert fast.status == reference.status == "ok" and fast.stats["steps"] == reference.stats["steps"]
    np.testing.assert_allclose(fast.rows[:, :5], reference.rows[:, :5], rtol=0, atol=1e-12)


def _load_in_a_fresh_process(cache: str) -> str:
    script = ("from simulate.kernels import llvm; from simulate.models import MODELS;"
              "llvm.rhs_address(MODELS['vehicle'], 'baumgarte');"
              "print(llvm._kernels[('vehicle', 'baumgarte')].from_cache)")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True,
                          env=os.environ | {loader.CACHE_ENV: cache})
    return done.stdout.strip()


def test_a_second_process_loads_the_machine_code_and_a_damaged_file_is_compiled_afresh(tmp_path):
    cache = str(tmp_path / "cache")
    assert [_load_in_a_fresh_process(cache) for _ in range(2)] == ["False", "True"]
    (code,) = (tmp_path / "cache" / "kernels").glob("*.o")
    size = code.stat().st_size
    code.write_bytes(code.read_bytes()[:size // 2])  # cut short: loading it would abort the process
    assert _load_in_a_fresh_process(cache) == "False"
    assert code.stat().st_size == size  # written again, whole
    assert _load_in_a_fresh_process(cache) == "True"


def _sources_in_a_fresh_process(cache: str, model_file: str) -> list:
    """What ``llvm._source`` gives in a fresh process with the cache folder ``cache`` for
    the vehicle's baumgarte and acceleration on ``model_file``, and how often it translated."""
    script = textwrap.dedent(f"""\
        import json
        from simulate.kernels import llvm
        from simulate.formulations import FORMULATIONS
        from simulate.models import MODELS, loader
        translated = []
        module = llvm._module
        llvm._module = lambda *a: translated.append(1) or module(*a)
        sources = [llvm._source(MODELS["vehicle"], FORMULATIONS["baumgarte"].kernels),
                   llvm._source(loader.load({model_file!r}), FORMULATIONS["acceleration"].kernels)]
        print(json.dumps([source if isinstance(source, str) else repr(source) for source in sources]
                         + [len(translated)]))
        """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True,
                          env=os.environ | {loader.CACHE_ENV: cache})
    return json.loads(done.stdout)


def test_a_second_process_reads_the_ir_and_the_verdicts_from_the_cache_and_a_damaged_file_is_translated_afresh(
        tmp_path):
    _declaration(tmp_path, "max-forces", "[-sp.Max(vx, 0), mass * g]")  # untranslatable
    cache, model_file = str(tmp_path / "cache"), str(tmp_path / "max-forces.py")
    first, second = (_sources_in_a_fresh_process(cache, model_file) for _ in range(2))
    assert first[:2] == second[:2] and (first[2], second[2]) == (2, 0)
    assert first[0].startswith("; ModuleID") and "Untranslatable" in first[1] and "max" in first[1]
    stored = sorted((tmp_path / "cache" / "kernels").glob("ir-*.ll"))
    assert len(stored) == 2
    for path in stored:  # cut short: a text that is not the translation's is never used
        path.write_bytes(path.read_bytes()[:-10])
    assert _sources_in_a_fresh_process(cache, model_file) == first[:2] + [2]


def test_the_c_api_methods_and_messages_are_cyrks_own():
    from CyRK import get_error_message  # CyRK's package, here only
    from CyRK.cy.pyhelpers import find_ode_method_int

    assert cyrk_api.METHOD_NUMBERS == {name: int(find_ode_method_int(name)) for name in cyrk_api.METHOD_NUMBERS}
    for status in (-8, -2, -1, 0, 1):
        assert cyrk_api.api().message(status) == get_error_message(status)


def test_a_cyrk_without_the_c_api_is_refused_in_one_line():
    with pytest.raises(UsageError, match=r"^backend 'cyrk': the installed CyRK has no solve function .*--backend scipy$"):
        cyrk_api._Api(ctypes.CDLL(None))  # this process's own symbols: none of CyRK's


def test_cyrks_cpu_check_runs_and_its_refusal_is_one_line(tmp_path):
    # CyRK's package checks for AVX2 on import; cyrk_api, which does not import it, runs the
    # same check from its file: CyRK's own here, then one that refuses, as on a CPU without AVX2
    import CyRK

    cyrk_api.check_cpu(Path(CyRK.__file__).parent)  # this CPU has AVX2: no error
    (tmp_path / "_cpu_check.py").write_text(
        "def check_cpu():\n    raise ImportError('This build of CyRK is compiled for AVX2 but this CPU does not\\n"
        "support it, so CyRK cannot run here.\\n\\nTo build a copy...')\n")
    with pytest.raises(UsageError) as refused:
        cyrk_api.check_cpu(tmp_path)
    assert str(refused.value) == ("backend 'cyrk': This build of CyRK is compiled for AVX2 but this CPU does not "
                                  "support it, so CyRK cannot run here. (use --backend scipy)")


def test_the_default_backend_is_cyrk_where_llvmlite_compiles_the_run(tmp_path, monkeypatch):
    # run.default_backend's rule (docs/compiled.md#the-default-backend)
    _declaration(tmp_path, "max-default", "[-sp.Max(vx, 0), mass * g]")  # untranslatable: numba's on cyrk
    cases = [("pendulum", "acceleration", None, "cyrk"), ("vehicle", "baumgarte", "DOP853", "cyrk"),
             ("knife-edge", "acceleration", "RK23", "cyrk"), ("pendulum", "acceleration", "Radau", "scipy"),
             ("pendulum", "velocity-naive", None, "scipy"), ("pendulum", "projection", None, "scipy"),
             ("pendulum", "ggl", None, "ida"), ("pendulum", "rattle", None, "python"),
             (str(tmp_path / "max-default.py"), "acceleration", None, "scipy")]
    for model, formulation, method, backend in cases:
        assert Run(model=model, formulation=formulation, method=method).backend_name() == backend, (model, formulation)
    monkeypatch.setattr(cyrk_backend, "_can_run", lambda: False)  # CyRK missing, untested, or the CPU without AVX2
    assert Run().backend_name() == "scipy"
