"""Recording must not dominate a run, and reading must stay bounded: driftlab's MCAP writer
and reader against the plain ``mcap`` package on the same samples, in the same test (ratios,
not absolute rates: the machines are shared), and the writer's memory while it records."""

import tracemalloc

import pytest

from benchmarks import memory, recording
from simulate.recording import McapRecorder
from simulate.run import FLUSH_ROWS


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_writing_and_reading_are_at_least_twice_as_fast_as_the_plain_mcap_package():
    rows = {row["benchmark"]: row for row in recording.run(quick=True)}  # checks the readers agree first
    write, read = rows["MCAP write, pendulum samples"], rows["MCAP read to a DataFrame"]
    assert write["ratio"] >= 2, write
    assert read["ratio"] >= 2, read


def test_the_writer_holds_one_chunk_not_the_run(tmp_path):
    fields, rows = recording.sample_rows(300_000)  # 34 MB of message records
    recorder = McapRecorder(tmp_path / "run.mcap", "pendulum", fields)
    tracemalloc.start()
    try:
        for start in range(0, len(rows), FLUSH_ROWS):
            recorder.write(rows[start:start + FLUSH_ROWS])
        recorder.finish({"status": "ok"})
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 8e6, f"{peak / 1e6:.1f} MB held while writing"


@pytest.mark.slow
def test_a_million_samples_stay_far_below_the_memory_budget_at_every_stage():
    for row in memory.run(quick=True):
        assert row["driftlab"] < memory.BUDGET_MB / 2, row
