"""The benchmarks run and compare like with like (their timings are not asserted: speed is
measured by ``python -m benchmarks``, not by tests)."""

import pytest

from benchmarks import rhs, study


def test_rhs_benchmark_runs_and_compares_the_same_numbers():
    results = rhs.run(quick=True)  # rhs.run checks both sides agree to 1e-12 first
    assert [r["benchmark"] for r in results] == ["rhs evaluation, pendulum", "rhs evaluation, vehicle"]
    assert all(r["driftlab"] > 0 and r["baseline"] > 0 and r["ratio"] > 0 for r in results)


@pytest.mark.slow
def test_study_benchmark_times_recording_against_the_same_runs_in_memory():
    (row,) = study.run(quick=True)
    assert row["unit"] == "s" and row["driftlab"] > 0 and row["baseline"] > 0
