"""The reader on files that are not what they should be: cut short, with bytes flipped or
inserted, not MCAP at all, MCAP from another tool. Whatever the bytes, ``analyze.load``
either returns samples that are the original's (a prefix of them when the file was cut) or
raises ``RecordingError`` naming the file; nothing else escapes."""

import io

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

import analyze
from simulate import Run, record, simulate
from simulate.recording import message_class

RUN = Run(model="pendulum", duration=25.0, sample_dt=1e-3)  # 25,001 samples: three chunks


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    folder = tmp_path_factory.mktemp("robustness")
    path = folder / "run.mcap"
    record(RUN, path)
    rows = simulate(RUN).rows
    return folder, path.read_bytes(), rows


def load_bytes(folder, data: bytes, name="mutated.mcap"):
    path = folder / name
    path.write_bytes(data)
    return analyze.load(path)


def assert_samples_of(recording, rows):
    """Bit-exact: the recording's samples are the first ones of ``rows``, all of them unless truncated."""
    values = recording.data.to_numpy()
    assert values.shape[1] == rows.shape[1]
    assert values.tobytes() == rows[:len(values)].tobytes()
    if not recording.truncated:
        assert len(values) == len(rows)


def test_a_valid_recording_reads_bit_exact_with_several_chunks(recorded):
    folder, data, rows = recorded
    recording = load_bytes(folder, data)
    assert not recording.truncated and recording.status == "ok"
    assert recording.data.to_numpy().tobytes() == rows.tobytes()
    assert list(recording.data.columns) == list(simulate(Run(model="pendulum", duration=0.1)).fields)


def test_a_file_cut_inside_a_chunk_gives_the_samples_before_the_cut(recorded):
    folder, data, rows = recorded
    recording = load_bytes(folder, data[:len(data) // 2], "cut.mcap")
    assert recording.truncated and recording.status == "truncated"
    assert "cut at byte" in recording.reason
    assert len(rows) // 3 < len(recording.data) < len(rows)  # whole chunks, and what decompresses of the cut one
    assert_samples_of(recording, rows)


def test_analyze_summary_shows_a_truncated_run(recorded, cli):
    folder, data, _ = recorded
    (folder / "cut-for-cli.mcap").write_bytes(data[:len(data) // 2])
    result = cli("analyze", "summary", str(folder / "cut-for-cli.mcap"))
    assert result.returncode == 0 and "truncated" in result.stdout, result.stderr


def test_a_file_cut_in_its_summary_keeps_every_sample_and_says_it_was_cut(recorded):
    folder, data, rows = recorded
    recording = load_bytes(folder, data[:-30])
    assert recording.truncated and recording.status == "ok"  # the run record is there; the file's end is not
    assert_samples_of(recording, rows)


@pytest.mark.parametrize("content, what", [
    (b"", "empty file"),
    (b"definitely not an mcap file", "not an MCAP file"),
    (b"\x89MCA", "cut inside its first bytes"),
])
def test_what_is_not_mcap_is_named(tmp_path, content, what):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(analyze.RecordingError, match=what) as error:
        analyze.load(path)
    assert str(path) in str(error.value)


def streamed(path) -> tuple[np.ndarray, list[int]]:
    """The samples ``read_blocks`` hands on, as rows, and the size of each block."""
    blocks = list(analyze.read_blocks(path))
    rows = np.column_stack([np.concatenate([block[name] for block in blocks]) for name in blocks[0]])
    return rows, [len(block["t"]) for block in blocks]


def test_streamed_blocks_are_the_samples_a_chunk_at_a_time(recorded):
    folder, data, rows = recorded
    streamed_rows, sizes = streamed(load_bytes(folder, data).path)
    assert streamed_rows.tobytes() == rows.tobytes()
    assert len(sizes) == 3 and max(sizes) < len(rows)  # never the run at once
    cut = load_bytes(folder, data[:len(data) // 2], "cut.mcap")  # a cut file streams what load recovers
    assert streamed(cut.path)[0].tobytes() == cut.data.to_numpy().tobytes()


def test_a_stream_meets_a_flipped_byte_as_a_recording_error_naming_the_file(recorded):
    folder, data, _ = recorded
    corrupted = bytearray(data)
    corrupted[len(data) // 3] ^= 0x40
    path = folder / "flipped-stream.mcap"
    path.write_bytes(bytes(corrupted))
    with pytest.raises(analyze.RecordingError, match="corrupted") as raised:
        for _ in analyze.read_blocks(path):
            pass
    assert str(path) in str(raised.value)


@pytest.mark.parametrize("most", [1, 1000, 25_001, 10**6])
def test_a_preview_keeps_an_even_spread_of_at_most_most_samples(recorded, most):
    folder, data, rows = recorded
    whole = load_bytes(folder, data)
    preview = analyze.load(whole.path, most=most)
    every = preview.every
    assert every & (every - 1) == 0 and (every == 1 or len(rows) / every > most / 2)  # the smallest power of two
    assert preview.data.to_numpy().tobytes() == rows[::every].tobytes() and len(preview.data) <= most
    assert (preview.metadata, preview.parameters) == (whole.metadata, whole.parameters)
    assert [r.name for r in preview.description.residuals] == [r.name for r in whole.description.residuals]
    blocks = list(preview.blocks(4096))  # every sample again, from the file
    assert max(len(b["t"]) for b in blocks) <= 4096
    again = np.column_stack([np.concatenate([b[name] for b in blocks]) for name in blocks[0]])
    assert again.tobytes() == rows.tobytes()


def test_a_flipped_byte_in_a_chunk_is_a_clear_error(recorded, cli):
    folder, data, _ = recorded
    corrupted = bytearray(data)
    corrupted[len(data) // 3] ^= 0x40
    path = folder / "flipped.mcap"
    path.write_bytes(bytes(corrupted))
    with pytest.raises(analyze.RecordingError, match="corrupted"):
        analyze.load(path)
    result = cli("analyze", "summary", str(path))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and str(path) in result.stderr


def _foreign(topic: str, payloads, fields=("t", "x")) -> bytes:
    """An MCAP as the ``mcap`` package's own Writer writes it (schema and channel inside the
    first chunk, no data CRC), with payloads as protobuf serializes them."""
    stream = io.BytesIO()
    writer = Writer(stream, compression=CompressionType.ZSTD, chunk_size=4096)
    writer.start()
    schema = register_schema(writer, message_class("foreign", fields))
    channel = writer.register_channel(topic, "protobuf", schema)
    for i, payload in enumerate(payloads):
        writer.add_message(channel, i, payload, i)
    writer.finish()
    return stream.getvalue()


def test_another_writers_layout_is_decoded_by_protobuf(tmp_path):
    cls = message_class("foreign", ("t", "x"))
    values = [(0.5 * i, 0.0 if i % 3 else -1.5 * i) for i in range(2000)]  # zeros: fields left out
    data = _foreign("/foreign/state", [cls(t=t, x=x).SerializeToString() for t, x in values])
    recording = load_bytes(tmp_path, data)
    assert recording.model == "foreign" and not recording.truncated and recording.metadata == {}
    np.testing.assert_array_equal(recording.data.to_numpy(), np.array(values))


def test_an_mcap_without_our_topics_is_named(tmp_path):
    data = _foreign("/camera/image", [b"\x09" + bytes(8)] * 3)
    with pytest.raises(analyze.RecordingError, match=r"not a driftlab recording.*/camera/image") as error:
        load_bytes(tmp_path, data, "camera.mcap")
    assert "camera.mcap" in str(error.value)


def _mutations(draw_length):
    return st.one_of(
        st.tuples(st.just("cut"), st.integers(0, draw_length)),
        st.tuples(st.just("flip"), st.integers(0, draw_length - 1), st.integers(1, 255)),
        st.tuples(st.just("insert"), st.integers(0, draw_length), st.binary(min_size=1, max_size=16)),
    )


def _mutate(data: bytes, mutation) -> bytes:
    kind, offset, *rest = mutation
    if kind == "cut":
        return data[:offset]
    if kind == "flip":
        return data[:offset] + bytes([data[offset] ^ rest[0]]) + data[offset + 1:]
    return data[:offset] + rest[0] + data[offset:]


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_fuzz_mutated_recordings_give_original_samples_or_a_recording_error(recorded, data):
    folder, original, rows = recorded
    mutation = data.draw(_mutations(len(original)))
    mutated = _mutate(original, mutation)
    try:
        recording = load_bytes(folder, mutated)
    except analyze.RecordingError as error:
        assert str(folder / "mutated.mcap") in str(error) and "\n" not in str(error)
        return
    assert_samples_of(recording, rows)


def test_the_numpy_fast_path_only_takes_a_schema_of_doubles_numbered_in_order(tmp_path):
    """A fixed64 field has the same wire type (and bytes) as a double: the fast path must
    leave it to protobuf, which gives the integer, not the double with those bits."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    file = descriptor_pb2.FileDescriptorProto(name="other.proto", package="other", syntax="proto3")
    message = file.message_type.add(name="State")
    message.field.add(name="t", number=1, type=descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE)
    message.field.add(name="count", number=2, type=descriptor_pb2.FieldDescriptorProto.TYPE_FIXED64)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("other.State"))
    stream = io.BytesIO()
    writer = Writer(stream, compression=CompressionType.ZSTD, chunk_size=4096)  # chunks of messages only
    writer.start()
    schema = writer.register_schema("other.State", "protobuf",
                                    descriptor_pb2.FileDescriptorSet(file=[file]).SerializeToString())
    channel = writer.register_channel("/other/state", "protobuf", schema)
    for i in range(1, 1001):
        writer.add_message(channel, i, cls(t=float(i), count=i).SerializeToString(), i)
    writer.finish()
    recording = load_bytes(tmp_path, stream.getvalue())
    np.testing.assert_array_equal(recording.data["count"], np.arange(1, 1001, dtype=float))
