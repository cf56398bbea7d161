"""Recordings read back by third-party readers (the plain ``mcap`` library with protobuf
decoding, and ``rerun mcap check``), bit-exact and deterministic."""

import subprocess
import sys

import numpy as np
import pytest
from plain_mcap import read_with_plain_mcap

import analyze
from simulate import Run, record, simulate

RUNS = {
    "pendulum": Run(model="pendulum", parameters={"v0": 2.0}, duration=3.0),
    "vehicle": Run(model="vehicle", duration=20.0),
}


@pytest.mark.parametrize("model", RUNS)
def test_plain_mcap_reader_gets_every_value_bit_exact(model, tmp_path):
    run = RUNS[model]
    path = tmp_path / "run.mcap"
    assert record(run, path).status == "ok"
    expected = simulate(run)
    summary, channel, names, rows, log_times, metadata = read_with_plain_mcap(path)
    assert channel.topic == f"/{model}/state" and channel.message_encoding == "protobuf"
    assert tuple(names) == expected.fields
    assert rows.tobytes() == expected.rows.tobytes()  # bit-exact, every field of every sample
    np.testing.assert_array_equal(log_times, np.rint(expected.column("t") * 1e9).astype(np.int64))
    required = {"pendulum": {"t", "x", "y", "vx", "vy", "R"},
                "vehicle": {"t", "x", "y", "theta", "vx", "vy", "omega", "R_F", "R_R"}}[model]
    assert required <= set(names)
    meta = metadata["run"]
    assert meta["model"] == model and meta["formulation"] == "acceleration" and meta["method"] == "RK45"
    assert meta["status"] == "ok" and float(meta["duration"]) == run.duration
    assert float(meta["stats.steps"]) == len(rows) - 1 and float(meta["stats.nfev"]) > 0
    assert meta["version.numpy"] == np.__version__
    assert "stats.wall_time_s" not in meta


def test_file_layout_is_indexed_zstd_with_summary(tmp_path):
    path = tmp_path / "run.mcap"
    record(Run(model="pendulum", duration=60.0, rtol=1e-8, atol=1e-10), path)
    summary, *_ = read_with_plain_mcap(path)
    assert summary.statistics.message_count > 1000
    assert summary.chunk_indexes and all(c.compression == "zstd" for c in summary.chunk_indexes)
    assert all(c.message_index_offsets for c in summary.chunk_indexes)
    # the model's description first (a file cut short keeps it), the run's outcome last
    assert [index.name for index in summary.metadata_indexes] == ["model", "run"]
    assert summary.metadata_indexes[0].offset < summary.chunk_indexes[0].chunk_start_offset


def test_the_data_sections_crc_combined_from_its_parts_is_zlibs():
    """The writer combines each chunk's CRC into the data section's (recording.crc32_combine)
    rather than reading its bytes twice: the same value as zlib's CRC of the bytes joined."""
    import zlib

    from simulate.recording import crc32_combine

    generator = np.random.default_rng(3)
    for first, second in [(0, 0), (1, 0), (0, 7), (13, 1), (1000, 123_457), (5, 1 << 20)]:
        a, b = generator.bytes(first), generator.bytes(second)
        assert crc32_combine(zlib.crc32(a), zlib.crc32(b), len(b)) == zlib.crc32(a + b)


def test_same_run_twice_gives_identical_bytes(tmp_path):
    first, second = tmp_path / "a.mcap", tmp_path / "b.mcap"
    for path in (first, second):
        record(RUNS["vehicle"], path)
    assert first.read_bytes() == second.read_bytes()


def test_every_parameter_and_the_initial_state_are_recorded(tmp_path):
    path = tmp_path / "run.mcap"
    record(Run(model="vehicle", parameters={"drag": 0.3}, duration=1.0, rtol=1e-6), path)
    meta = analyze.load(path).metadata
    assert meta["parameter.drag"] == "0.3" and meta["parameter.wheelbase"] == "1.0"
    assert {f"parameter.{p}" for p in ("mass", "steer_mean", "steer_amplitude", "steer_frequency",
                                       "drive_force")} <= set(meta)
    assert meta["rtol"] == "1e-06" and meta["atol"] == "1e-09"  # atol follows rtol (docs/tolerances.md)
    assert {f"initial.{s}" for s in ("x", "y", "theta", "vx", "vy", "omega")} <= set(meta)


def test_timing_is_recorded_only_on_request(tmp_path):
    path = tmp_path / "run.mcap"
    record(RUNS["pendulum"], path, timing=True)
    assert float(analyze.load(path).metadata["stats.wall_time_s"]) > 0


@pytest.mark.parametrize("model", RUNS)
def test_recorded_residuals_agree_with_residuals_recomputed_from_states(model, tmp_path):
    path = tmp_path / "run.mcap"
    record(RUNS[model], path)
    recording = analyze.load(path)
    recomputed = analyze.recomputed_residuals(recording)
    for name in recomputed:
        recorded = recording.data[name].to_numpy()
        scale = max(1.0, np.max(np.abs(recorded)))
        np.testing.assert_allclose(recomputed[name].to_numpy(), recorded, rtol=0, atol=1e-13 * scale)
    assert np.max(np.abs(recomputed.iloc[:, 0])) > 1e-9  # there is drift to compare


def test_uniform_sampling_from_dense_output(tmp_path):
    path = tmp_path / "grid.mcap"
    record(Run(model="pendulum", duration=2.0, sample_dt=0.01, rtol=1e-9, atol=1e-12), path)
    data = analyze.load(path).data
    np.testing.assert_allclose(data["t"], np.arange(201) * 0.01, rtol=0, atol=1e-12)
    every_step = simulate(Run(model="pendulum", duration=2.0, rtol=1e-9, atol=1e-12))
    x_at_grid = np.interp(data["t"], every_step.column("t"), every_step.column("x"))
    assert np.max(np.abs(data["x"] - x_at_grid)) < 1e-3  # same trajectory, coarse interpolation check


@pytest.mark.parametrize("model", RUNS)
def test_rerun_mcap_check_reports_no_issue(model, tmp_path, rerun_cli):
    path = tmp_path / "run.mcap"
    record(RUNS[model], path)
    result = subprocess.run([rerun_cli, "mcap", "check", "--full", str(path)], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    lines = [line for line in result.stdout.splitlines() if f"/{model}/state" in line]
    assert len(lines) == 1 and lines[0].split()[0] == "ok" and lines[0].split()[-1] == "—", result.stdout


def test_analyze_reads_recordings_without_the_simulator(tmp_path):
    """``analyze`` depends on the MCAP file only: it works with ``simulate`` unimportable."""
    path = tmp_path / "run.mcap"
    record(RUNS["vehicle"], path)
    script = ("import sys; sys.modules['simulate'] = None\n"
              "import analyze\n"
              f"run = analyze.load({str(path)!r})\n"
              "print(run.model, len(run.data), analyze.summarize([run]).loc[0, 'status'])\n")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["vehicle", str(len(simulate(RUNS["vehicle"]).rows)), "ok"]


def test_an_interrupted_run_leaves_no_file_and_keeps_the_old_one(tmp_path, monkeypatch):
    path = tmp_path / "run.mcap"
    record(RUNS["pendulum"], path)
    before = path.read_bytes()

    def interrupt(t):
        if t > 1.0:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        record(RUNS["pendulum"], path, on_progress=interrupt, overwrite=True)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["run.mcap"]  # the temporary file is gone


def test_a_write_failing_on_the_chunk_thread_is_raised_at_the_next_block_and_leaves_no_file(tmp_path):
    """Blocks are encoded and written on the chunk thread: its error reaches the caller at its
    next hand-over (or at finish), and the temporary file is discarded, the old file kept."""
    from simulate.models import MODELS
    from simulate.recording import McapRecorder

    path = tmp_path / "run.mcap"
    path.write_bytes(b"the old file")
    fields = MODELS["pendulum"].fields
    recorder = McapRecorder(path, "pendulum", fields)

    class Full:  # a disk that fills once the header and schema are on it
        def __init__(self, file):
            self.file = file

        def write(self, data):
            raise OSError(28, "No space left on device")

    recorder._writer._stream = Full(recorder._writer._stream)
    rows = np.zeros((20_000, len(fields))) + np.arange(20_000)[:, None]  # more than a chunk
    with pytest.raises(OSError, match="No space"):
        for _ in range(4):  # the first failure surfaces at one of the next hand-overs at the latest
            recorder.write(rows)
        recorder.finish({"status": "ok"})
    recorder.abort()
    assert path.read_bytes() == b"the old file"
    assert [p.name for p in tmp_path.iterdir()] == ["run.mcap"]
