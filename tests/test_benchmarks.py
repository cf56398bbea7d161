"""The benchmarks run and compare like with like (their timings are not asserted: speed is
measured by ``python -m benchmarks``, not by tests)."""

from benchmarks import rhs


def test_rhs_benchmark_runs_and_compares_the_same_numbers():
    results = rhs.run(quick=True)  # rhs.run checks both sides agree to 1e-12 first
    assert [r["benchmark"] for r in results] == ["rhs evaluation, pendulum", "rhs evaluation, vehicle"]
    assert all(r["driftlab"] > 0 and r["baseline"] > 0 and r["ratio"] > 0 for r in results)
