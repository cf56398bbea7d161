"""A run's samples and description -> one MCAP file.

Each sample is one protobuf message on ``/<model>/state`` whose fields are the model's
columns (``Model.fields``), all doubles. The schema is a FileDescriptorSet built from those
names, so any MCAP tool decodes fields rather than bytes. The payloads are encoded with
numpy, a whole block at a time: a message of doubles is a fixed layout of field tags and
little-endian floats (every field written, zeros too, which is valid protobuf and keeps
each message the same size). ``log_time`` is the simulation time in ns, and nothing else in
the file depends on the clock, so the same run gives the same bytes.

The file is written under a temporary name beside the target, locked while it is written,
and renamed when complete (``analyze.locked_files``): the output path holds either the previous
file or a finished recording, never a torso.

With a scene (``simulate/scene.py``, ``--scene``), a second channel ``/<model>/scene`` of
``foxglove.SceneUpdate`` messages follows the state topic's chunks, in chunks of its own.
"""

from __future__ import annotations

import os
import re
import struct
import zlib
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from functools import lru_cache
from pathlib import Path

import numpy as np
import zstandard
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, ChunkIndex, DataEnd, Header, Message, Metadata, MetadataIndex, Schema,
                          Statistics, SummaryOffset)
from mcap.writer import MCAP0_MAGIC as MCAP_MAGIC
from mcap_protobuf.schema import register_schema

from analyze.locked_files import LockedTemporary, remove_stale_temporaries
from analyze.mcap_wire import HEADER_FIELDS, MESSAGE_HEADER, fixed_layout

from simulate.errors import UsageError

SCHEMA_PACKAGE = "driftlab"
COMPRESSIONS = ("zstd", "none")  # of a recording's chunks
BLOCKS_IN_FLIGHT = 2  # blocks of rows handed to the chunk thread and not yet encoded: bounds the memory held
RUN_METADATA = "run"
MODEL_METADATA = "model"  # the model's description (docs/model-description.md), written before the samples


CRC_POLYNOMIAL = 0xEDB88320  # CRC-32 (zlib's), reflected


def _multiply_mod_p(a: int, b: int) -> int:
    """a b modulo the CRC-32 polynomial, both as reflected polynomials (zlib's multmodp)."""
    m, product = 1 << 31, 0
    while True:
        if a & m:
            product ^= b
            if not a & (m - 1):
                return product
        m >>= 1
        b = (b >> 1) ^ CRC_POLYNOMIAL if b & 1 else b >> 1


_X_TO_2_TO_K = [1 << 30]  # x^(2^k) modulo the polynomial, k = 0..31
for _ in range(31):
    _X_TO_2_TO_K.append(_multiply_mod_p(_X_TO_2_TO_K[-1], _X_TO_2_TO_K[-1]))


@lru_cache(maxsize=64)
def _shift(length: int) -> int:
    """x^(8 length) modulo the polynomial: multiply by x^(2^k) for each bit k of 8 length
    (chunks written as they are all have one length: this is computed once)."""
    power, n, k = 1 << 31, length, 3
    while n:
        if n & 1:
            power = _multiply_mod_p(_X_TO_2_TO_K[k & 31], power)
        n >>= 1
        k += 1
    return power


def crc32_combine(crc1: int, crc2: int, length2: int) -> int:
    """The CRC-32 of A + B from crc1 of A, crc2 of B and B's length (zlib's crc32_combine,
    which Python's zlib does not expose): a chunk's bytes need not be read twice."""
    return _multiply_mod_p(_shift(length2), crc1) ^ crc2


def topic(model_name: str) -> str:
    return f"/{model_name}/state"


def message_class(model_name: str, fields: tuple[str, ...]):
    """A protobuf message class with one double field per column, numbered from 1, named
    after the model as an identifier: ``slider-crank`` -> ``SliderCrankState``."""
    file = descriptor_pb2.FileDescriptorProto(
        name=f"{SCHEMA_PACKAGE}/{model_name}.proto", package=SCHEMA_PACKAGE, syntax="proto3")
    words = re.split(r"[^0-9A-Za-z]+", model_name)
    message = file.message_type.add(name="".join(word.capitalize() for word in words) + "State")
    for number, name in enumerate(fields, start=1):
        message.field.add(name=name, number=number, type=descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE,
                          label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(f"{SCHEMA_PACKAGE}.{message.name}"))


class PayloadEncoder:
    """Encodes rows of doubles as MCAP message records, protobuf payloads with every field present.

    The records' layout (``analyze.mcap_wire``, which the reader's fast path shares) has a
    fixed size, so a block of them is one numpy structured array: the constant bytes come
    from a template row, and only the times, sequence numbers and doubles are written.
    """

    def __init__(self, field_count: int, channel_id: int = 1):
        layout = fixed_layout(field_count, channel_id)
        offsets = layout.offsets
        self.size = layout.payload_size  # of one payload
        self.record_size = layout.record_size
        self.dtype = np.dtype({"names": [*HEADER_FIELDS, *(f"f{i}" for i in range(field_count))],
                               "formats": [kind for kind, _ in HEADER_FIELDS.values()] + ["<f8"] * field_count,
                               "offsets": [offset for _, offset in HEADER_FIELDS.values()] + list(offsets),
                               "itemsize": layout.record_size})
        # the doubles in runs of equal spacing (9 bytes apart while the tags take one byte, 10
        # with two...): each run is one strided (unaligned) view, filled row by row in one copy
        # rather than a pass over every record per field
        self._runs, start = [], 0
        while start < field_count:
            end = start + 1
            while end < field_count and (end == start + 1 or offsets[end] - offsets[end - 1] == offsets[start + 1] - offsets[start]):
                end += 1
            self._runs.append((start, end, offsets[start], offsets[start + 1] - offsets[start] if end - start > 1 else 8))
            start = end
        self.template = layout.template

    def empty(self, count: int) -> np.ndarray:
        """``count`` records with their constant bytes set: only ``fill`` is left to do."""
        records = np.empty(count, dtype=self.dtype)
        records.view(np.uint8).reshape(count, self.record_size)[:] = self.template
        return records

    def fill(self, records: np.ndarray, rows: np.ndarray, first_sequence: int) -> np.ndarray:
        """Writes ``rows`` (column 0 is t in s) into ``records``; returns their log times."""
        log_times = np.rint(rows[:, 0] * 1e9).astype(np.uint64)
        records["log_time"] = log_times
        records["publish_time"] = log_times
        records["sequence"] = (first_sequence + np.arange(len(rows), dtype=np.uint64)) & 0xFFFFFFFF
        raw = records.view(np.uint8)
        for start, end, offset, step in self._runs:
            np.ndarray((len(records), end - start), dtype="<f8", buffer=raw, offset=offset,
                       strides=(self.record_size, step))[:] = rows[:, start:end]
        return log_times

    def encode(self, rows: np.ndarray) -> bytes:
        """All rows' payloads alone, concatenated: message i is ``[i * size, (i + 1) * size)``."""
        records = self.empty(len(rows))
        self.fill(records, rows, 0)
        return records.view(np.uint8).reshape(len(rows), self.record_size)[:, MESSAGE_HEADER:].tobytes()


def check_writable(path: Path) -> None:
    """Refuse an output path before any work is done on the run."""
    if path.is_dir():
        raise UsageError(f"output path {str(path)!r} is a directory")
    if path.suffix != ".mcap":
        raise UsageError(f"output path {str(path)!r} must end in .mcap")
    for folder in (path.parent, *path.parent.parents):
        if folder.exists() and not folder.is_dir():
            raise UsageError(f"cannot write {str(path)!r}: {str(folder)!r} is not a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise UsageError(f"cannot create the output folder {str(path.parent)!r}: {error.strerror}") from None
    if not os.access(path.parent, os.W_OK):
        raise UsageError(f"output folder {str(path.parent)!r} is not writable")


class ChunkWriter:
    """A small MCAP writer for one channel of rows of doubles, a chunk at a time with numpy,
    and any other channels of already serialized messages (``add_message``).

    The ``mcap`` package's Writer builds every message record in Python (~200,000 per
    second); here a chunk's message records are one numpy array (``PayloadEncoder``) and its
    message index another, so the cost per sample is a few array copies and zstd. The first
    channel registered is the rows'; messages of the others (few: a decimated scene) go
    into chunks of their own, so that a rows' chunk stays one fixed-layout array. Every
    other record (header, schema, channel, metadata, chunk and summary records) is
    serialized by ``mcap.records``, so the layout is the spec's: schema and channel first,
    zstd chunks each followed by its message index, then the metadata, the data end (with
    the data section's CRC) and a summary with statistics, chunk and metadata indexes and
    summary offsets. The method names are the ``mcap`` Writer's, so that
    ``mcap_protobuf.schema.register_schema`` and ``McapRecorder`` use either.
    """

    def __init__(self, stream, field_count: int, chunk_size: int = 1024 * 1024, compression: str = "zstd"):
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression {compression!r}: must be one of {', '.join(map(repr, COMPRESSIONS))}")
        self._compression = "" if compression == "none" else compression  # MCAP's name for none is ""
        self._stream = stream
        self._field_count = field_count
        self._chunk_size = chunk_size
        # level -5 (zstd's fast mode): zstd is most of a chunk's cost, and doubles hardly
        # compress at any level (figures: docs/recordings.md)
        self._compressor = zstandard.ZstdCompressor(level=-5)
        # the rows' blocks are encoded, compressed, checksummed and written on a thread of their
        # own (numpy's copies, zstd and crc32 let go of the GIL), in the order handed on; the
        # caller's thread waits for them (_drain) before it writes any record itself, and meets
        # an error of theirs at its next add_rows or record
        self._compressing = ThreadPoolExecutor(1, thread_name_prefix="mcap-chunk")
        self._in_flight: deque = deque()  # futures of the blocks handed on, oldest first
        self._broken = False  # a block failed on the thread: the later ones are not written
        self._offset = 0
        self._crc = 0  # of the data section, for the DataEnd record
        self._schemas: list[Schema] = []
        self._channel: Channel | None = None  # the rows'
        self._channels: list[Channel] = []  # every channel, the rows' first
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._statistics = Statistics(message_count=0, schema_count=0, channel_count=0, attachment_count=0,
                                      metadata_count=0, chunk_count=0, message_start_time=0, message_end_time=0,
                                      channel_message_counts={})
        self._encoder = self._buffer = self._log_times = None  # the chunk being filled: set up with the channel
        self._filled = 0
        self._rows_written = 0  # the rows' message sequence numbers
        self._messages = bytearray()  # the other channels' chunk being filled
        self._message_index: dict[int, list[tuple[int, int]]] = {}  # channel id -> (log time, offset) in it

    def start(self, profile: str = "", library: str = "driftlab") -> None:
        self._drain()
        self._emit(MCAP_MAGIC)
        self._emit_record(Header(profile=profile, library=library))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        self._drain()
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._statistics.schema_count += 1
        self._emit_record(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int, metadata=None) -> int:
        """The first channel registered takes ``add_rows``; any later one, ``add_message``."""
        self._drain()
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=dict(metadata or {}))
        self._channels.append(channel)
        self._statistics.channel_count = len(self._channels)
        self._emit_record(channel)
        if self._channel is not None:
            return channel.id
        self._channel = channel
        self._encoder = PayloadEncoder(self._field_count, self._channel.id)
        self._chunk_rows = max(1, self._chunk_size // self._encoder.record_size)
        # one chunk buffer, only ever touched by the chunk thread: filled, compressed and written there
        self._buffer = self._encoder.empty(self._chunk_rows)
        self._log_times = np.empty(self._chunk_rows, dtype=np.uint64)
        return self._channel.id

    def add_rows(self, rows: np.ndarray, owned: bool = False) -> None:
        """One message per row (column 0 is t in s, the log and publish time), encoded on the
        chunk thread; ``owned``: the caller never changes ``rows`` again (else they are copied)."""
        rows = np.asarray(rows, dtype=float) if owned else np.array(rows, dtype=float)
        self._collect(BLOCKS_IN_FLIGHT - 1)
        self._in_flight.append(self._compressing.submit(self._add_rows, rows))

    def add_rows_made(self, make) -> None:
        """The rows ``make()`` returns, made on the chunk thread: what it reads must stay as it is
        until ``BLOCKS_IN_FLIGHT`` more blocks have been handed on (at most that many are in flight)."""
        self._collect(BLOCKS_IN_FLIGHT - 1)
        self._in_flight.append(self._compressing.submit(self._add_rows, make))

    def _collect(self, keep: int) -> None:
        """Wait until at most ``keep`` blocks are in flight; a finished block's error is raised here."""
        in_flight = self._in_flight
        while in_flight and (len(in_flight) > keep or in_flight[0].done()):
            in_flight.popleft().result()

    def _drain(self) -> None:
        """Every block handed on, written (or its error raised): the file's state is this thread's again."""
        self._collect(0)

    def _add_rows(self, rows: np.ndarray) -> None:
        """On the chunk thread: ``rows`` into the chunk being filled, each full chunk into the file."""
        if self._broken:
            return
        try:
            rows = rows() if callable(rows) else rows
            if rows.ndim != 2 or rows.shape[1] != self._field_count:
                raise ValueError(f"rows of shape {rows.shape}: must be (n, {self._field_count})")
            self._fill_rows(rows)
        except BaseException:
            self._broken = True
            raise

    def _fill_rows(self, rows: np.ndarray) -> None:
        done = 0
        while done < len(rows):
            take = min(len(rows) - done, self._chunk_rows - self._filled)
            part = slice(self._filled, self._filled + take)
            self._log_times[part] = self._encoder.fill(self._buffer[part], rows[done:done + take],
                                                       self._rows_written)
            self._filled += take
            self._rows_written += take
            done += take
            if self._filled == self._chunk_rows:
                self._finish_rows_chunk()

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        """One serialized message on a channel other than the rows' (the ``mcap`` Writer's signature)."""
        if not 1 < channel_id <= len(self._channels):
            raise ValueError(f"channel {channel_id} is not a registered channel of messages")
        self._drain()
        self._message_index.setdefault(channel_id, []).append((log_time, len(self._messages)))
        builder = RecordBuilder()
        Message(channel_id=channel_id, log_time=log_time, data=data, publish_time=publish_time,
                sequence=sequence).write(builder)
        self._messages += builder.end()
        if len(self._messages) >= self._chunk_size:
            self._finish_messages_chunk()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._finish_chunk()
        offset = self._offset
        length = self._emit_record(Metadata(name=name, metadata=dict(data)))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))
        self._statistics.metadata_count += 1

    def finish(self) -> None:
        self._finish_chunk()  # (its _drain raises a block's error before anything more is written)
        self._emit_record(DataEnd(data_section_crc=self._crc))
        summary_start = self._offset
        builder, offsets = RecordBuilder(), []
        groups = [(Opcode.SCHEMA, self._schemas), (Opcode.CHANNEL, self._channels),
                  (Opcode.STATISTICS, [self._statistics]), (Opcode.CHUNK_INDEX, self._chunk_indexes),
                  (Opcode.METADATA_INDEX, self._metadata_indexes)]
        for opcode, records in groups:
            if records:
                group_start = builder.count
                for record in records:
                    record.write(builder)
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + group_start,
                                             group_length=builder.count - group_start))
        summary_offset_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = builder.end()
        # the footer's CRC covers the summary and the footer up to the CRC itself
        footer_start = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start)
        crc = zlib.crc32(footer_start, zlib.crc32(summary))
        self._stream.write(summary + footer_start + struct.pack("<I", crc) + MCAP_MAGIC)
        self._compressing.shutdown()

    def abandon(self) -> None:
        """Stop without completing the file (its temporary is discarded): the blocks not started are
        dropped, the one in progress finishes (it may be writing), and the chunk thread ends."""
        self._broken = True
        self._in_flight.clear()
        self._compressing.shutdown(wait=True, cancel_futures=True)

    def _finish_chunk(self) -> None:
        """Every chunk in progress into the file, before a record whose offset or CRC counts it."""
        self._drain()
        self._finish_rows_chunk()
        self._finish_messages_chunk()

    def _finish_rows_chunk(self) -> None:
        count, self._filled = self._filled, 0
        if not count:
            return
        # the message index: (log_time, offset of the record in the uncompressed chunk) per message
        entries = np.empty((count, 2), dtype="<u8")
        entries[:, 0] = self._log_times[:count]
        entries[:, 1] = np.arange(count, dtype=np.uint64) * self._encoder.record_size
        records = self._buffer.view(np.uint8)[:count * self._encoder.record_size]
        self._emit_chunk(memoryview(records), {self._channel.id: entries})

    def _finish_messages_chunk(self) -> None:
        if not self._messages:
            return
        records, self._messages = bytes(self._messages), bytearray()
        indexes, self._message_index = self._message_index, {}
        self._emit_chunk(records, {channel_id: np.array(entries, dtype="<u8").reshape(-1, 2)
                                   for channel_id, entries in sorted(indexes.items())})

    def _emit_chunk(self, records, indexes: dict[int, np.ndarray]) -> None:
        """A zstd chunk of ``records``, then a message index per channel in it (entries: log
        time, offset). Both CRCs are taken of the bytes at hand, so that the data section's
        CRC only combines them (crc32_combine) rather than reading the chunk again."""
        size = len(records)
        crc = zlib.crc32(records)
        if self._compression:
            compressed = self._compressor.compress(records)
            data_crc = zlib.crc32(compressed)
        else:
            compressed, data_crc = records, crc
        start = min(int(entries[:, 0].min()) for entries in indexes.values())
        end = max(int(entries[:, 0].max()) for entries in indexes.values())
        # the Chunk record (mcap.records.Chunk's layout) written as its header and the data itself:
        # the data is not copied into a record builder first
        kind = self._compression.encode()
        header = struct.pack(f"<BQQQQII{len(kind)}sQ", Opcode.CHUNK, 8 * 3 + 4 + 4 + len(kind) + 8 + len(compressed),
                             start, end, size, crc, len(kind), kind, len(compressed))
        chunk_offset = self._offset
        self._emit(header)
        self._stream.write(compressed)  # (_emit, with the CRC the chunk thread computed)
        self._crc = crc32_combine(self._crc, data_crc, len(compressed))
        self._offset += len(compressed)
        chunk_length = len(header) + len(compressed)
        index_offsets, index_start = {}, self._offset
        for channel_id, entries in indexes.items():
            index_offsets[channel_id] = self._offset
            self._emit(struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + entries.nbytes, channel_id, entries.nbytes)
                       + entries.tobytes())
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_offset,
            chunk_length=chunk_length, message_index_offsets=index_offsets,
            message_index_length=self._offset - index_start, compression=self._compression, compressed_size=len(compressed),
            uncompressed_size=size))
        stats = self._statistics
        stats.message_start_time = start if stats.chunk_count == 0 else min(start, stats.message_start_time)
        stats.message_end_time = max(end, stats.message_end_time)
        for channel_id, entries in indexes.items():
            stats.channel_message_counts[channel_id] = stats.channel_message_counts.get(channel_id, 0) + len(entries)
            stats.message_count += len(entries)
        stats.chunk_count += 1

    def _emit_record(self, record) -> int:
        builder = RecordBuilder()
        record.write(builder)
        data = builder.end()
        self._emit(data)
        return len(data)

    def _emit(self, data: bytes) -> None:
        self._stream.write(data)
        self._crc = zlib.crc32(data, self._crc)
        self._offset += len(data)


class McapRecorder:
    """Streams sample blocks into a temporary MCAP file; ``finish`` completes and renames it.
    A ``scene`` (``simulate.scene.SceneStream``) sees every block too, and its messages are
    written on their own channel when the file is finished."""

    def __init__(self, path: Path, model_name: str, fields: tuple[str, ...], model: dict[str, str] | None = None,
                 scene=None, compression: str = "zstd"):
        self.path = Path(path)
        remove_stale_temporaries(self.path)
        try:
            self._temporary = LockedTemporary(self.path)
        except OSError as error:
            raise UsageError(f"cannot write {str(self.path)!r}: {error.strerror}") from None
        self._writer = ChunkWriter(self._temporary.file, len(fields), compression=compression)
        self._writer.start(profile="", library="driftlab")
        schema_id = register_schema(self._writer, message_class(model_name, fields))
        self._writer.register_channel(topic(model_name), "protobuf", schema_id)
        self._scene = scene
        if scene is not None:
            scene_schema_id = register_schema(self._writer, scene.message_class)
            self._scene_channel = self._writer.register_channel(scene.topic, "protobuf", scene_schema_id)
        if model is not None:  # first, so that a recording cut short still describes its model
            self._writer.add_metadata(MODEL_METADATA, model)
        # on disk now, not when the first block fills the buffer: the compiled backend hands
        # its samples on only after its solve, and a file that stays empty until then looks
        # like a run that never started
        self._temporary.file.flush()

    def write(self, rows: np.ndarray, owned: bool = False) -> None:
        """``rows`` into the file (on the chunk thread: ``owned``, the caller never changes them again)."""
        self._writer.add_rows(rows, owned)  # encoded into the chunk in progress: at most two blocks wait
        if self._scene is not None:
            self._scene.take(rows)  # keeps a decimated few

    def write_made(self, make) -> None:
        """The rows ``make()`` returns (``ChunkWriter.add_rows_made``): made on the chunk thread
        unless a scene must see them here."""
        if self._scene is not None:
            self.write(make(), owned=True)
            return
        self._writer.add_rows_made(make)

    def finish(self, metadata: dict[str, str], path: Path | None = None) -> None:
        """Complete the file and move it to ``path`` (default: the path it was opened for)."""
        if self._scene is not None:
            for sequence, (log_time, data) in enumerate(self._scene.messages()):
                self._writer.add_message(self._scene_channel, log_time, data, log_time, sequence)
        self._writer.add_metadata(RUN_METADATA, metadata)
        self._writer.finish()
        self._temporary.commit(path or self.path)

    def abort(self) -> None:
        self._writer.abandon()
        self._temporary.discard()
