"""The reader on damage that looks like something milder: a corrupted file that could pass
for a truncated one, files that are not files, bodies of zeros, metadata of the wrong type.
Each is refused with a one-line ``RecordingError`` naming the file (``analyze`` exit 2)."""

import os
import struct
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader

import analyze
from simulate import Run, record
from simulate.models import MODELS
from simulate.recording import McapRecorder

PENDULUM = MODELS["pendulum"]

RUN = Run(model="pendulum", duration=25.0, sample_dt=1e-3)  # three chunks


@pytest.fixture(scope="module")
def recording_bytes(tmp_path_factory):
    path = tmp_path_factory.mktemp("corruption") / "run.mcap"
    record(RUN, path)
    return path.read_bytes()


def first_chunk_offset(data: bytes, folder) -> int:
    """Where the first chunk record starts, as the plain ``mcap`` reader's summary says."""
    path = folder / "for-index.mcap"
    path.write_bytes(data)
    with open(path, "rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    return min(chunk.chunk_start_offset for chunk in chunks)


def assert_refused(path, cli, *words):
    with pytest.raises(analyze.RecordingError) as error:
        analyze.load(path)
    message = str(error.value)
    assert str(path) in message and "\n" not in message
    for word in words:
        assert word in message
    result = cli("analyze", "summary", str(path))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and str(path) in result.stderr
    return message


def test_a_chunk_claiming_more_bytes_than_the_file_with_an_intact_summary_is_corrupted(recording_bytes, tmp_path,
                                                                                    cli):
    """Issue 13, item 3: the first chunk's length set to 2^63-1, the footer left valid. A cut
    file has no intact summary; this one does, so it is corrupted, not truncated."""
    data = bytearray(recording_bytes)
    offset = first_chunk_offset(recording_bytes, tmp_path)
    assert data[offset] == 0x06  # the chunk opcode
    data[offset + 1:offset + 9] = struct.pack("<Q", 2**63 - 1)
    path = tmp_path / "long-chunk.mcap"
    path.write_bytes(bytes(data))
    assert_refused(path, cli, "corrupted")


def test_a_fifo_is_refused_without_blocking(tmp_path):
    path = tmp_path / "x.mcap"
    os.mkfifo(path)
    for target in (path, tmp_path):  # named, or found in a folder
        result = subprocess.run([sys.executable, "-m", "analyze.cli", "summary", str(target)], capture_output=True,
                                text=True, timeout=120)  # opening a FIFO blocks until a writer comes: never
        assert result.returncode == 2 and "Traceback" not in result.stderr
        assert result.stderr.count("\n") == 1 and f"{path}: not a regular file" in result.stderr


def test_a_recording_padded_with_zeros_is_corrupted_and_read_quickly(recording_bytes, tmp_path, cli):
    """As ``truncate -s`` leaves it: the file's own bytes, then a sparse run of zeros (1 GiB:
    read record by record, 9 zero bytes at a time, it would take minutes)."""
    path = tmp_path / "padded.mcap"
    path.write_bytes(recording_bytes)
    os.truncate(path, len(recording_bytes) + 2**30)
    assert_refused(path, cli, "corrupted")


def test_a_file_cut_then_filled_with_zeros_is_corrupted(recording_bytes, tmp_path, cli):
    """A crash that leaves the file its full size with zeros after the cut (a common
    file-system outcome): not a truncation whose samples could be trusted as they are."""
    for cut in (len(recording_bytes) // 2, first_chunk_offset(recording_bytes, tmp_path)):
        path = tmp_path / f"zero-filled-{cut}.mcap"
        path.write_bytes(recording_bytes[:cut] + bytes(len(recording_bytes) - cut))
        assert_refused(path, cli, "corrupted")


def test_a_body_of_zeros_after_the_magic_is_corrupted(tmp_path, cli):
    path = tmp_path / "zeros.mcap"
    path.write_bytes(b"\x89MCAP0\r\n" + bytes(4096))
    assert_refused(path, cli)


def test_bytes_after_the_closing_magic_are_corrupted(recording_bytes, tmp_path, cli):
    path = tmp_path / "trailing.mcap"
    path.write_bytes(recording_bytes + b"\x01garbage")
    assert_refused(path, cli, "corrupted")


@pytest.mark.parametrize("key, value", [("parameter.length", "x"), ("stats.nfev", "many")])
def test_a_metadata_number_that_is_not_one_is_named(key, value, tmp_path, cli):
    """Issue 13, item 18: the message names the field and its value."""
    path = tmp_path / "crafted.mcap"
    recorder = McapRecorder(path, PENDULUM.name, PENDULUM.fields)
    recorder.write(np.zeros((3, len(PENDULUM.fields))) + np.arange(3)[:, None])
    metadata = {"schema": "driftlab.run/1", "model": "pendulum", "formulation": "acceleration", "method": "RK45",
                "rtol": "1e-06", "atol": "1e-09", "duration": "2.0", "status": "ok", "reason": "",
                "parameter.length": "1.0", "parameter.mass": "1.0", "parameter.g": "9.81", "parameter.v0": "1.0"}
    recorder.finish(metadata | {key: value})
    with pytest.raises(analyze.RecordingError) as error:
        analyze.load(path)
    assert key in str(error.value) and repr(value) in str(error.value) and "corrupted" not in str(error.value)
    result = cli("analyze", "summary", str(path))
    assert result.returncode == 2 and "Traceback" not in result.stderr and key in result.stderr


def test_a_symlink_loop_is_named_as_one(tmp_path, cli):
    loop = tmp_path / "loop.mcap"
    loop.symlink_to(loop)
    result = cli("analyze", "summary", str(loop))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "no such file" not in result.stderr and "symbolic links" in result.stderr
