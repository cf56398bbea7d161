"""The one elimination (``formulations.elimination.solve_in_place``) and its two compiled
forms agree bit for bit: numba's compilation of the same function, and the llvmlite
kernels' unrolled generator (``kernels.llvm._solve_function``), on random systems, on
systems that pivot at every column, with ties and zero factors, and on singular ones."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest
from llvmlite import ir

from simulate.formulations.elimination import solve_in_place
from simulate.kernels import llvm

pytest.importorskip("numba")
from simulate.kernels.templates import solve_in_place as numba_solve_in_place  # noqa: E402

_solvers: dict = {}


def llvm_solver(size: int):
    """The llvmlite kernels' ``solve`` for ``size`` rows, compiled as the kernels are
    (``llvm._llvm``'s machine, opt 3), behind an exported wrapper that returns 0 or 1."""
    if size not in _solvers:
        module = ir.Module(name=f"solve{size}")
        solve = llvm._solve_function(module, size)
        wrapper = ir.Function(module, ir.FunctionType(llvm.INDEX, [llvm.POINTER, llvm.POINTER]), "solve_entry")
        builder = ir.IRBuilder(wrapper.append_basic_block("entry"))
        builder.ret(builder.zext(builder.call(solve, wrapper.args), llvm.INDEX))
        binding, machine, _ = llvm._llvm()
        parsed = binding.parse_assembly(str(module))
        parsed.verify()
        passes = binding.create_pass_builder(machine, binding.create_pipeline_tuning_options(speed_level=3))
        passes.getModulePassManager().run(parsed, passes)
        engine = binding.create_mcjit_compiler(parsed, machine)
        engine.finalize_object()
        function = ctypes.CFUNCTYPE(ctypes.c_int64, ctypes.c_void_p, ctypes.c_void_p)(
            engine.get_function_address("solve_entry"))
        _solvers[size] = (engine, function)
    return _solvers[size][1]


def three_ways(A: np.ndarray, b: np.ndarray):
    """(solved, x) from the Python function on lists, numba's and the generator's."""
    A_list, b_list = A.tolist(), b.tolist()
    python = solve_in_place(A_list, b_list), np.array(b_list)
    A_numba, b_numba = A.copy(), b.copy()
    numba = numba_solve_in_place(A_numba, b_numba), b_numba
    A_ir, b_ir = np.ascontiguousarray(A, dtype=np.float64).copy(), b.astype(np.float64).copy()
    generated = bool(llvm_solver(len(b))(A_ir.ctypes.data, b_ir.ctypes.data)), b_ir
    return python, numba, generated


def assert_same_bits(A, b) -> bool:
    (solved, x), *others = three_ways(A, b)
    for other_solved, other_x in others:
        assert other_solved == solved
        if solved:
            assert x.view(np.int64).tolist() == other_x.view(np.int64).tolist()
    if solved:  # and the solution is one (independent truth: LAPACK)
        np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-8, atol=1e-10)
    return solved


def test_random_systems():
    rng = np.random.default_rng(24)
    for size in range(1, 8):
        for _ in range(20):
            A = rng.normal(size=(size, size)) * rng.choice([1e-3, 1.0, 1e3], size=(size, 1))
            assert assert_same_bits(A, rng.normal(size=size))


def test_augmented_systems_pivot_at_every_column():
    """[M -G^T; G 0], as the formulations build it: the zero block makes the constraint rows
    pivot, and G's entries larger than M's make the lower rows win from the first column."""
    rng = np.random.default_rng(7)
    for n, k in ((2, 1), (3, 2), (4, 2), (4, 3)):
        for _ in range(10):
            M = np.diag(rng.uniform(0.1, 2.0, n))
            G = rng.normal(scale=10.0, size=(k, n))
            A = np.block([[M, -G.T], [G, np.zeros((k, k))]])
            assert assert_same_bits(A, rng.normal(size=n + k))


def test_reversed_permutation_ties_and_zero_factors():
    size = 6
    reversed_rows = np.eye(size)[::-1] * np.arange(1.0, size + 1)  # pivots every column to the bottom row
    assert assert_same_bits(reversed_rows + 1e-3 * np.triu(np.ones((size, size))), np.arange(size, dtype=float))
    ties = np.array([[1.0, 2.0, 0.0], [-1.0, 0.0, 3.0], [1.0, -1.0, 1.0]])  # |A[i][0]| tie: the first wins
    assert assert_same_bits(ties, np.array([1.0, -2.0, 0.5]))
    diagonal = np.diag([2.0, 0.5, 3.0, 0.25])  # every factor zero: each row skipped
    assert assert_same_bits(diagonal, np.array([1.0, 2.0, 3.0, 4.0]))


def test_singular_systems():
    rng = np.random.default_rng(3)
    # rank 2 in dyadic numbers (every step exact): the third column's pivot is 0.0 exactly
    rank_two = np.array([[4.0, 2.0, 0.0, 1.0], [2.0, 4.0, 2.0, 0.0], [6.0, 6.0, 2.0, 1.0], [8.0, 4.0, 0.0, 2.0]])
    assert not assert_same_bits(rank_two, rng.normal(size=4))
    zero_column = rng.normal(size=(3, 3))
    zero_column[:, 0] = 0.0
    assert not assert_same_bits(zero_column, rng.normal(size=3))
    M, G = np.eye(2), np.zeros((1, 2))  # a constraint row that has lost its rank (the pendulum at its pivot)
    assert not assert_same_bits(np.block([[M, -G.T], [G, np.zeros((1, 1))]]), np.ones(3))
