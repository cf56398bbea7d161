"""The benchmarks run and compare like with like (their timings are not asserted: speed is
measured by ``python -m benchmarks``, not by tests)."""

from benchmarks import rhs


def test_rhs_benchmark_runs_and_compares_the_same_numbers():
    results = rhs.run(number=20, repeat=1)  # rhs.run checks both sides agree to 1e-12 first
    assert [r["benchmark"] for r in results] == ["rhs pendulum", "rhs vehicle"]
    assert all(r["driftlab_us"] > 0 and r["baseline_us"] > 0 for r in results)
