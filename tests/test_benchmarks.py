"""The benchmarks run and compare like with like (their timings are not asserted: speed is
measured by ``python -m benchmarks``, not by tests)."""

import pytest

from benchmarks import rhs, study


def test_rhs_benchmark_runs_and_compares_the_same_numbers():
    results = rhs.run(quick=True)  # rhs.run checks both sides agree to 1e-12 first
    assert [r["benchmark"] for r in results] == ["rhs evaluation, pendulum", "rhs evaluation, vehicle"]
    assert all(r["driftlab"] > 0 and r["baseline"] > 0 and r["ratio"] > 0 for r in results)


def test_study_benchmark_times_recording_against_the_same_runs_in_memory():
    (row,) = study.recording_cost(quick=True, models=["pendulum"])  # the same code as every model's
    assert row["benchmark"] == "default study, 13 runs, end to end"
    assert row["unit"] == "s" and row["driftlab"] > 0 and row["baseline"] > 0


def test_cpu_time_counts_every_process_of_the_tree(tmp_path):
    """The main job's benchmark charges a command the CPU time of its worker processes too: a
    forkserver pool's workers (grandchildren) spin for 4 x 0.5 s of CPU time, measured in
    the workers themselves."""
    import sys

    from benchmarks.cpu import cost

    spin = ("import multiprocessing, time\n"
            "from concurrent.futures import ProcessPoolExecutor\n"
            "def spin(seconds):\n"
            "    started = time.process_time()\n"
            "    while time.process_time() - started < seconds: pass\n"
            "if __name__ == '__main__':\n"
            "    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context('forkserver')) as pool:\n"
            "        list(pool.map(spin, [0.5] * 4))\n")
    script = tmp_path / "spin.py"  # (a pool's workers import their function from a file)
    script.write_text(spin)
    measured = cost([sys.executable, str(script)])
    assert measured.cpu >= 4 * 0.5 and measured.wall > 0


def test_the_benchmarks_page_shows_the_last_full_benchmark_run():
    """docs/benchmarks.md's results table is the one ``python -m benchmarks`` wrote from results.json,
    and results.json is a full run: every benchmark, not --quick."""
    import json

    from benchmarks.__main__ import PAGE, RESULTS, TABLE, table

    results = json.loads(RESULTS.read_text())
    assert results["quick"] is False
    shown = TABLE.search(PAGE.read_text())
    assert shown and shown.group(0) == shown.group(1) + table(results) + shown.group(2)
    names = " ".join(row["benchmark"] for row in results["results"])
    for expected in ("rhs evaluation", "time per step, cyrk", "sweep", "MCAP write", "MCAP read", "peak RSS, report",
                     "peak RSS, replay", "replay", "study"):
        assert expected in names, expected


def test_compiled_benchmark_times_help_against_the_numpy_import():
    from benchmarks import compiled

    row = compiled.help_time(repeat=1)
    assert row["benchmark"] == "simulate --help" and row["driftlab"] > 0 and row["baseline"] > 0


@pytest.mark.slow  # nbsolve2_ivp compiles in every process (6 to 20 s)
def test_compiled_benchmark_compares_the_same_steps_as_nbsolve2_ivp():
    pytest.importorskip("CyRK")
    from benchmarks import compiled

    row = compiled.per_step_against_nbsolve(duration=5.0, repeat=1)  # it asserts equal step counts first
    assert row["unit"] == "us" and row["driftlab"] > 0 and row["baseline"] > 0


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_compiled_benchmark_runs_end_to_end_on_both_sides(tmp_path):
    pytest.importorskip("CyRK")
    from benchmarks import compiled

    row = compiled.end_to_end(5.0, tmp_path)  # the run twice into one file (the first fills the kernel cache)
    assert row["unit"] == "s" and row["driftlab"] > 0 and row["baseline"] > 0 and "steps" in row["against"]
