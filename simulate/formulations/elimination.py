"""The elimination that solves every augmented system, written once: the Python
formulations call ``solve_in_place`` as it is (on lists of floats), the numba kernels
compile this very function (``simulate.kernels.templates``: on 2-D arrays), and
``simulate.kernels.llvm`` emits its operations in the same order; tests/test_elimination.py
holds the three to the same bits.

Plain Python that numba compiles unchanged: rows are read as ``A[row][col]`` (a list's
row or an array's view). Only ``swap_rows`` has a second form, numba's, since an array's
rows cannot be swapped by reference; it computes nothing.
"""

from __future__ import annotations


def swap_rows(A, i: int, j: int) -> None:
    """Rows ``i`` and ``j`` of ``A`` exchanged: a list's by reference (the cheapest in
    Python: entry by entry cost the vehicle's right-hand side a fifth more), an array's as
    copies (its rows are views); ``simulate.kernels.templates`` gives numba the same for
    2-D arrays, entry by entry."""
    if isinstance(A, list):
        A[i], A[j] = A[j], A[i]
    else:
        A[[i, j]] = A[[j, i]]


def solve_in_place(A, b) -> bool:
    """Solve ``A x = b`` by Gaussian elimination with partial pivoting (as LAPACK's dgesv;
    the augmented systems are at most a few rows, where a call into LAPACK costs more than
    the arithmetic: docs/compiled.md). ``b`` becomes ``x``; False if ``A`` is singular.
    Python floats round as the compiled code does (numba does not fuse multiply-adds), so
    the Python and compiled right-hand sides agree bit for bit."""
    size = len(b)
    for col in range(size):
        pivot = col
        for row in range(col + 1, size):  # the first largest |A[row][col]|
            if abs(A[row][col]) > abs(A[pivot][col]):
                pivot = row
        if A[pivot][col] == 0.0:
            return False
        if pivot != col:
            swap_rows(A, col, pivot)
            b[col], b[pivot] = b[pivot], b[col]
        pivot_row, pivot_value, pivot_b = A[col], A[col][col], b[col]
        for row in range(col + 1, size):
            target = A[row]
            factor = target[col] / pivot_value
            if factor == 0.0:  # nothing to eliminate (a diagonal mass matrix: most rows)
                continue
            for j in range(col, size):
                target[j] -= factor * pivot_row[j]
            b[row] -= factor * pivot_b
    for row in range(size - 1, -1, -1):
        total, coefficients = b[row], A[row]
        for j in range(row + 1, size):
            total -= coefficients[j] * b[j]
        b[row] = total / coefficients[row]
    return True
