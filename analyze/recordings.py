"""MCAP -> runs: a tidy pandas DataFrame per recording, plus its run metadata.

This reads any MCAP file with a protobuf topic ``/<model>/state`` of double fields, a
metadata record ``model`` (the model's description, docs/model-description.md) and a
metadata record ``run``, whichever tool wrote it: ``analyze`` never imports ``simulate``.

The file is read once, front to back, a chunk at a time; memory holds one chunk and the
columns (``load``), one chunk and an even spread of at most ``most`` samples (``load(path,
most=N)``: a long run's preview), or one chunk (``read_blocks``: the samples handed on as
they are decoded). Chunks in driftlab's own layout are decoded with numpy
(``_Decoder.fast``), any other with protobuf. A file that is not a readable recording raises ``RecordingError``
saying which file and what is wrong; one cut short (a run killed while recording) gives
the samples it still holds, with ``truncated`` set.
"""

from __future__ import annotations

import math
import os
import stat
import struct
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from io import BytesIO
from pathlib import Path

import numpy as np
import pandas as pd
import zstandard
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.descriptor import FieldDescriptor
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, DataEnd, Footer, Message, Metadata, Schema, Statistics

from analyze.description import Description, DescriptionError, describe
from analyze.mcap_wire import fixed_layout

STATE_TOPIC_SUFFIX = "/state"
RUN_METADATA = "run"
MODEL_METADATA = "model"  # written first: a file cut short still describes its model
MAGIC = b"\x89MCAP0\r\n"
# What one chunk may inflate to: at most its declared size, at most MAX_INFLATION times its
# compressed size (or 4 KiB, whichever is more) and at most MAX_CHUNK. Writers' chunks are 1
# to 4 MiB; driftlab's compress 1.3x (moving) to 6x (a state at rest): a 390-byte chunk
# declaring 8 MiB of zeros, 9-byte records to the Python loop, is a decompression bomb
MAX_CHUNK = 2**28  # bytes, uncompressed: 256 MiB
MAX_INFLATION = 100
MIN_INFLATED = 2**12


def inflation_limit(compressed: int) -> int:
    """The most bytes a chunk of ``compressed`` bytes may decompress to."""
    return min(MAX_CHUNK, max(MIN_INFLATED, MAX_INFLATION * compressed))


class RecordingError(ValueError):
    """A file that is not a readable driftlab recording; the message names the file."""


class NoReadableRecording(RecordingError):
    """Every file given was unreadable (``load_each(paths, unreadable)`` names each)."""


class _Bad(Exception):
    """What is wrong with the file being read (``load`` adds its name)."""


@dataclass
class Recording:
    path: Path
    model: str
    data: pd.DataFrame  # one row per sample; columns as the schema names them ("t", "x", ...)
    metadata: dict[str, str]  # the ``run`` record, as written
    parameters: dict[str, float] = field(default_factory=dict)
    stats: dict[str, float] = field(default_factory=dict)
    truncated: bool = False  # the file was cut short: ``data`` holds the samples it still had
    model_description: Description | None = None  # None: the file has no ``model`` record
    every: int = 1  # ``data`` holds every ``every``-th sample of the file (``load(path, most=N)``)

    @property
    def description(self) -> Description:
        """The model's description, checked against the fields when the file was read. A
        file without one can be read (its samples are there) but not analysed: asking for
        it is a ``RecordingError`` naming the file."""
        if self.model_description is None:
            raise RecordingError(f"{self.path}: no model description (metadata record {MODEL_METADATA!r}, "
                                 "key 'description'): the analysis needs it, see docs/model-description.md")
        return self.model_description

    def column_arrays(self) -> dict[str, np.ndarray]:
        """``data``'s columns as numpy arrays (name -> array, no copy), made once per ``data``:
        a column asked of the frame is a new pandas Series each time (a tenth of a millisecond;
        a report asked some 15,000 of them)."""
        made = self.__dict__.get("_column_arrays")
        if made is None or made[0] is not self.data:
            made = (self.data, {name: self.data[name].to_numpy() for name in self.data.columns})
            self.__dict__["_column_arrays"] = made
        return made[1]

    @property
    def formulation(self) -> str:
        return self.metadata.get("formulation", "")

    @property
    def status(self) -> str:
        return self.metadata.get("status", "")

    @property
    def reason(self) -> str:
        return self.metadata.get("reason", "")

    def number(self, key: str) -> float:
        """A numeric metadata entry (``rtol``, ``duration``...)."""
        return float(self.metadata[key])

    @property
    def label(self) -> str:
        return f"{self.formulation} {self.metadata.get('method', '')} rtol={self.metadata.get('rtol', '')}"

    def blocks(self, rows: int) -> Iterator[dict[str, np.ndarray]]:
        """Every sample of the run, at most ``rows`` at a time (column -> float array): from
        ``data``, or, where ``data`` holds only every ``every``-th, read from the file again
        a chunk at a time."""
        if self.every == 1:
            columns = {name: self.data[name].to_numpy(dtype=float) for name in self.data.columns}
            chunks = iter([columns]) if len(self.data) else iter(())
        else:
            chunks = read_blocks(self.path)
        for chunk in chunks:
            for start in range(0, len(chunk["t"]), rows):
                yield {name: values[start:start + rows] for name, values in chunk.items()}


def load(path: str | Path, most: int | None = None) -> Recording:
    """Read one recording, chunk by chunk; a file cut short gives what it holds, marked
    truncated. ``most``: keep only every ``every``-th sample, ``every`` the smallest power of
    two that leaves at most ``most`` (a preview whose size does not grow with the run)."""
    path = Path(path)
    with _reading(path):
        with _open_regular_file(path) as stream:
            scan = _Scan(stream, path, keep=most is None)
            if most is None:
                for _ in scan.blocks():
                    pass
                return scan.recording()
            preview = _Thinned(most)
            for block in scan.blocks():
                preview.add(block)
            return replace(scan.recording(), data=preview.frame(scan.columns), every=preview.stride)


def read_blocks(path: str | Path) -> Iterator[dict[str, np.ndarray]]:
    """The samples of one recording, handed on a chunk at a time as they are decoded
    (column -> array), with the checks of ``load``: a bad file raises ``RecordingError``,
    at its start or where the fault is met. Memory holds one chunk, whatever the run."""
    path = Path(path)
    with _reading(path):
        with _open_regular_file(path) as stream:
            yield from _Scan(stream, path, keep=False).blocks()


@contextmanager
def _reading(path: Path):
    """What goes wrong while ``path`` is read becomes one ``RecordingError`` naming the file."""
    try:
        yield
    except _Bad as error:
        raise RecordingError(f"{path}: {error}") from None
    except OSError as error:
        raise RecordingError(f"{path}: cannot read: {error.strerror}") from None
    except Exception as error:  # the file's bytes are not ours to trust: whatever they do, say which file
        detail = " ".join(str(error).split())  # one line, whatever the library said
        raise RecordingError(f"{path}: corrupted MCAP file ({type(error).__name__}: {detail})") from None


def _open_regular_file(path: Path):
    """``path`` opened for reading, unless it is not a regular file: opening a FIFO would
    block until a writer comes, and a device never ends. (O_NONBLOCK makes the open itself
    return at once; on a regular file it changes nothing.)"""
    descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    mode = os.fstat(descriptor).st_mode
    if not stat.S_ISREG(mode):
        os.close(descriptor)
        kind = "a FIFO" if stat.S_ISFIFO(mode) else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else \
            "a socket" if stat.S_ISSOCK(mode) else "not readable as a recording"
        raise _Bad(f"not a regular file ({kind})")
    return os.fdopen(descriptor, "rb")


class _Scan:
    """One pass over an MCAP file's records: schemas, channels, the ``run`` metadata, and the
    state channel's messages as blocks of columns. Chunks are checked against their CRC; the
    data section against the data end's CRC; the message count against the summary's. A file
    whose summary is intact (it ends with a footer whose CRC matches) was not cut short, so
    whatever else is wrong with it is corruption, never truncation."""

    def __init__(self, stream, path: Path, keep: bool = True):
        self.stream, self.path, self.keep = stream, path, keep  # keep: the samples, else hand them on
        self.size = os.fstat(stream.fileno()).st_size
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.decoders: dict[int, _Decoder] = {}  # per state channel
        self.samples: dict[int, _Columns | _Handed] = {}  # per state channel
        self.loose: dict[int, list[bytes]] = {}  # payloads of messages outside chunks, decoded in batches
        self.statistics: Statistics | None = None
        self.run: dict[str, str] | None = None
        self.model: dict[str, str] | None = None
        self.truncated = ""  # where the file ends early, if it does

    def blocks(self) -> Iterator[dict[str, np.ndarray]]:
        """Read the file; when the samples are not kept, hand them on as they are decoded."""
        stream = self.stream
        if self.size == 0:
            self.fail("empty file")
        head = stream.read(len(MAGIC))
        if head != MAGIC:
            self.fail("cut inside its first bytes" if MAGIC.startswith(head)
                      else "not an MCAP file (it does not start with the MCAP magic bytes)")
        self.summary_intact, self.expected = _summary_counts(stream, self.size)
        stream.seek(len(MAGIC))
        yield from self._read(stream)
        self._flush_loose()
        yield from self._handed()
        if not self.truncated:
            self._check_statistics()

    @property
    def columns(self) -> list[str]:
        """The state channel's fields (none before it is found)."""
        return next(iter(self.decoders.values())).columns if self.decoders else []

    def _handed(self) -> Iterator[dict[str, np.ndarray]]:
        for samples in self.samples.values():
            if isinstance(samples, _Handed):
                while samples.blocks:
                    yield dict(zip(samples.names, samples.blocks.pop(0)))

    def fail(self, what: str):
        raise _Bad(what)

    def cut_short(self, where: str) -> None:
        """The file ends early ``where``: truncated, unless its intact summary says it was complete."""
        if self.summary_intact:
            self.fail(f"corrupted: {where}, yet the file ends with an intact summary")
        self.truncated = where

    def _read(self, stream) -> Iterator[dict[str, np.ndarray]]:
        crc, in_data, summary, statistics, first = zlib.crc32(MAGIC), True, [], None, True
        while True:
            yield from self._handed()  # what the record before decoded
            position = stream.tell()
            head = stream.read(9)
            if len(head) < 9:
                self.cut_short(f"cut at byte {self.size}, {'inside the data' if in_data else 'in the summary'}")
                return
            opcode, length = struct.unpack("<BQ", head)
            if first and opcode != Opcode.HEADER:
                self.fail("not an MCAP file (no header record after the magic bytes)")
            first = False
            if opcode == 0:  # no MCAP record has opcode 0: zeros where a record starts (a zero-filled file)
                self.fail(f"corrupted: zero bytes where a record should start, at byte {position}")
            if length > self.size - position - 9:
                self.cut_short(f"cut at byte {self.size}, inside a {_name(opcode)} record starting at byte {position}")
                if opcode == Opcode.CHUNK:
                    try:
                        self._chunk(stream.read(), partial=True)
                    except Exception:  # its header is cut too, or garbled: nothing to recover from it
                        pass
                return
            content = stream.read(length)
            if in_data and opcode != Opcode.DATA_END:
                crc = zlib.crc32(content, zlib.crc32(head, crc))
            elif not in_data and opcode != Opcode.FOOTER:
                summary += (head, content)
            if opcode == Opcode.CHUNK and in_data:
                self._chunk(content)
            elif opcode == Opcode.MESSAGE and in_data:
                self._message(Message.read(_data(content), length))
            elif opcode == Opcode.SCHEMA:
                self._schema(Schema.read(_data(content)))
            elif opcode == Opcode.CHANNEL:
                self._channel(Channel.read(_data(content)))
            elif opcode == Opcode.METADATA and in_data:
                record = Metadata.read(_data(content))
                if record.name == RUN_METADATA:
                    self.run = dict(record.metadata)
                elif record.name == MODEL_METADATA:
                    self.model = dict(record.metadata)
            elif opcode == Opcode.STATISTICS and not in_data:
                statistics = Statistics.read(_data(content))
            elif opcode == Opcode.DATA_END and in_data:
                expected = DataEnd.read(_data(content)).data_section_crc
                if expected and expected != crc:
                    self.fail("corrupted: the data section does not match its CRC")
                in_data = False
            elif opcode == Opcode.FOOTER:
                footer = Footer.read(_data(content))
                if footer.summary_crc and footer.summary_crc != zlib.crc32(content[:16], zlib.crc32(b"".join(summary)
                                                                                                     + head)):
                    self.fail("corrupted: the summary does not match its CRC")
                end = stream.read(len(MAGIC) + 1)
                if not MAGIC.startswith(end):
                    self.fail("corrupted: the footer is not followed by the MCAP magic bytes and the file's end")
                if end != MAGIC:
                    self.cut_short("the file does not end with the MCAP magic bytes after its footer")
                self.statistics = statistics
                return

    def _schema(self, schema: Schema) -> None:
        self.schemas.setdefault(schema.id, schema)

    def _channel(self, channel: Channel) -> None:
        if channel.id in self.channels:
            return
        self.channels[channel.id] = channel
        if channel.topic.endswith(STATE_TOPIC_SUFFIX) and channel.message_encoding == "protobuf":
            if channel.schema_id not in self.schemas:
                self.fail(f"channel {channel.topic!r} refers to schema {channel.schema_id}, which the file lacks")
            if self.decoders and not self.keep:  # handed-on blocks would mix two runs
                self.fail(self._not_one_state_topic())
            self.decoders[channel.id] = _Decoder(self.schemas[channel.schema_id], channel.id)
            columns = self.decoders[channel.id].columns
            self.samples[channel.id] = _Columns(columns, self.expected.get(channel.id)) if self.keep else \
                _Handed(columns)
            self.loose[channel.id] = []

    def _message(self, message: Message) -> None:
        if message.channel_id in self.decoders:
            self.loose[message.channel_id].append(message.data)

    def _add(self, channel_id: int, block: list[np.ndarray]) -> None:
        """A block of samples (one array per field), after the loose messages before it in the file."""
        self._flush_loose()
        self.samples[channel_id].add(block)

    def _flush_loose(self) -> None:
        for channel_id, payloads in self.loose.items():
            if payloads:
                self.loose[channel_id] = []
                self._add(channel_id, self.decoders[channel_id].decode(payloads))

    def _chunk(self, content: bytes, partial: bool = False) -> None:
        """A chunk's messages; ``partial``: the chunk is cut short, recover what decompresses."""
        stream = _data(content)
        stream.read8(), stream.read8()  # message start and end times
        size, crc = stream.read8(), stream.read4()
        compression = stream.read_prefixed_string()
        data = content[stream.count + 8:]
        if not partial:
            records = _decompress(compression, data, size)
            if len(records) != size or (crc and zlib.crc32(records) != crc):
                self.fail("corrupted: a chunk does not match its size or CRC")
        else:
            records = _decompress_partial(compression, data, size)
        for channel_id, decoder in self.decoders.items():
            block = decoder.fast(records, partial)
            if block is not None:
                self._add(channel_id, block)
                return
        self._records(records, partial)

    def _records(self, records: bytes, partial: bool) -> None:
        """Any mix of schema, channel and message records (inside a chunk), the generic way."""
        messages: dict[int, list[bytes]] = {}
        position = 0
        while position < len(records):
            if len(records) - position < 9:
                break
            opcode, length = struct.unpack_from("<BQ", records, position)
            content = records[position + 9:position + 9 + length]
            if len(content) < length:
                if partial:
                    break
                self.fail("corrupted: a record inside a chunk overruns it")
            position += 9 + length
            if opcode == Opcode.SCHEMA:
                self._schema(Schema.read(_data(content)))
            elif opcode == Opcode.CHANNEL:
                self._channel(Channel.read(_data(content)))
            elif opcode == Opcode.MESSAGE:
                channel_id = struct.unpack_from("<H", content)[0]
                if channel_id in self.decoders:
                    messages.setdefault(channel_id, []).append(content[22:])
        for channel_id, payloads in messages.items():
            self._add(channel_id, self.decoders[channel_id].decode(payloads))

    def _check_statistics(self) -> None:
        counts = self.statistics.channel_message_counts if self.statistics else None
        for channel_id, samples in self.samples.items():
            found = samples.count
            if counts is not None and counts.get(channel_id, 0) != found:
                self.fail(f"corrupted: {found} messages on {self.channels[channel_id].topic!r}, "
                          f"the summary says {counts.get(channel_id, 0)}")

    def _not_one_state_topic(self) -> str:
        found = ", ".join(sorted(ch.topic for ch in self.channels.values())) or "no channels"
        where = f" ({self.truncated})" if self.truncated else ""
        return f"not a driftlab recording: no single '/<model>/state' protobuf topic (found: {found}){where}"

    def recording(self) -> Recording:
        """The run as read (its samples, if they were kept; else none)."""
        if len(self.decoders) != 1:
            self.fail(self._not_one_state_topic())
        ((channel_id, decoder),) = self.decoders.items()
        data = self.samples[channel_id].frame()
        metadata = self.run
        if metadata is None and self.truncated:  # the run record is written last: a cut file lacks it
            metadata = {"status": "truncated",
                        "reason": f"no '{RUN_METADATA}' record: {self.truncated}; {len(data)} samples recovered"}
        model = self.channels[channel_id].topic[1:-len(STATE_TOPIC_SUFFIX)]
        metadata = metadata or {}
        description = self._description(decoder.columns)
        parameters = _numbers(self.run if self.run is not None else self.model or {}, "parameter.", self.fail)
        if description is not None:
            if description.name != model:
                self.fail(f"invalid model description ({MODEL_METADATA!r} record, key description.name: "
                          f"{description.name!r}, but the state topic is {self.channels[channel_id].topic!r})")
            for prm in description.parameters:
                if prm.name not in parameters:
                    self.fail(f"no value of the parameter {prm.name!r} (key 'parameter.{prm.name}' of the "
                              f"{RUN_METADATA!r} or {MODEL_METADATA!r} record)")
                value = parameters[prm.name]
                if not math.isfinite(value) or (prm.positive and value <= 0):
                    self.fail(f"parameter.{prm.name} = {value:g}: the model description says it is "
                              + ("positive" if prm.positive else "a number") + " (a crafted or corrupted record)")
        return Recording(path=self.path, model=model, data=data, metadata=metadata, parameters=parameters,
                         stats=_numbers(metadata, "stats.", self.fail), truncated=bool(self.truncated),
                         model_description=description)

    def _description(self, fields: list[str]) -> Description | None:
        if self.model is None:
            return None
        if "description" not in self.model:
            self.fail(f"the {MODEL_METADATA!r} record has no key 'description'")
        try:
            return describe(self.model["description"], fields)
        except DescriptionError as error:
            self.fail(f"invalid model description ({MODEL_METADATA!r} record, key {error})")


class _Columns:
    """A state channel's samples, column by column. When the summary says how many there
    are, they are written into arrays of that size: one copy of the data in memory, whatever
    the file's size. Otherwise (a file cut short, or without statistics) each column is kept
    as one piece per chunk and joined at the end, one column at a time."""

    def __init__(self, names: list[str], expected: int | None):
        self.names, self.count = names, 0
        self.full = [np.empty(expected) for _ in names] if expected else None
        self.pieces: list[list[np.ndarray]] = [[] for _ in names]

    def add(self, block: list[np.ndarray]) -> None:
        n = len(block[0]) if block else 0
        if self.full is not None and self.count + n > len(self.full[0]):  # more than the summary said
            self.pieces, self.full = [[column[:self.count]] for column in self.full], None
        if self.full is not None:
            for column, values in zip(self.full, block):
                column[self.count:self.count + n] = values
        else:
            for pieces, values in zip(self.pieces, block):
                pieces.append(values)
        self.count += n

    def frame(self) -> pd.DataFrame:
        columns = {}
        for i, name in enumerate(self.names):
            if self.full is not None:
                columns[name] = self.full[i][:self.count]
            else:
                columns[name] = np.concatenate(self.pieces[i]) if self.pieces[i] else np.empty(0)
                self.pieces[i] = []  # this column's pieces go before the next one is joined
        return pd.DataFrame(columns, columns=self.names, copy=False)  # copy=False: no second copy


class _Handed:
    """A state channel's samples as they are decoded, waiting to be handed on (``read_blocks``)."""

    def __init__(self, names: list[str]):
        self.names, self.count, self.blocks = names, 0, []

    def add(self, block: list[np.ndarray]) -> None:
        self.blocks.append(block)
        self.count += len(block[0]) if block else 0

    def frame(self) -> pd.DataFrame:
        return pd.DataFrame({name: np.empty(0) for name in self.names}, columns=self.names)


class _Thinned:
    """Every ``stride``-th sample of those handed in, ``stride`` doubling whenever more than
    ``most`` would be kept: an even spread of ``most / 2`` to ``most`` samples (fewer for
    a short run, then all), in memory of that size whatever the run's length."""

    def __init__(self, most: int):
        if most < 1:
            raise ValueError(f"most = {most}: keep at least one sample")
        self.most, self.stride, self.seen, self.count = most, 1, 0, 0
        self.pieces: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []  # (sample numbers, columns)

    def add(self, block: dict[str, np.ndarray]) -> None:
        first = (-self.seen) % self.stride  # the block's first row whose number is a multiple of stride
        numbers = np.arange(self.seen + first, self.seen + len(block["t"]), self.stride)
        self.pieces.append((numbers, {name: values[first::self.stride].copy() for name, values in block.items()}))
        self.seen, self.count = self.seen + len(block["t"]), self.count + numbers.size
        while self.count > self.most:
            self.stride *= 2
            self.pieces = [(numbers[keep], {name: values[keep] for name, values in columns.items()})
                           for numbers, columns in self.pieces for keep in [numbers % self.stride == 0]]
            self.count = sum(numbers.size for numbers, _ in self.pieces)

    def frame(self, names: list[str]) -> pd.DataFrame:
        return pd.DataFrame({name: np.concatenate([columns[name] for _, columns in self.pieces] or [np.empty(0)])
                             for name in names}, columns=names)


class _Decoder:
    """A state channel's payloads -> (fields, samples) arrays of doubles.

    ``fast`` handles the fixed layout driftlab writes, with numpy, when the schema allows it:
    every field a double, numbered 1..N in order. Then a chunk made only of this channel's
    message records, each of one size with the N tags in order (every field present), is a
    numpy structured array; ``fast`` checks every constant byte (opcode, length, channel,
    tags) of every record before it trusts that. Anything else (another writer's layout,
    omitted zero fields, other channels in the chunk) goes through protobuf, in ``decode``.
    """

    def __init__(self, schema: Schema, channel_id: int):
        if schema.encoding != "protobuf":
            raise _Bad(f"schema {schema.name!r} is {schema.encoding!r}, not protobuf")
        pool = descriptor_pool.DescriptorPool()
        for file in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
            pool.Add(file)
        descriptor = pool.FindMessageTypeByName(schema.name)
        self.message_class = message_factory.GetMessageClass(descriptor)
        self.columns = [f.name for f in descriptor.fields]  # so that a run with no samples has its columns
        self.dtype = None
        fixed = all(f.type == FieldDescriptor.TYPE_DOUBLE and not f.is_repeated and f.containing_oneof is None
                    and f.number == i
                    for i, f in enumerate(descriptor.fields, start=1))
        if fixed and descriptor.fields:
            layout = fixed_layout(len(descriptor.fields), channel_id)  # driftlab's own (analyze.mcap_wire)
            self.record_size = layout.record_size
            self.mask = layout.constant
            self.constant = layout.template[layout.constant]
            self.dtype = np.dtype({"names": self.columns, "formats": ["<f8"] * len(self.columns),
                                   "offsets": list(layout.offsets), "itemsize": layout.record_size})

    def fast(self, records: bytes, partial: bool) -> np.ndarray | None:
        if self.dtype is None:
            return None
        count = len(records) // self.record_size
        if count == 0 or (len(records) % self.record_size and not partial):
            return None
        raw = np.frombuffer(records, dtype=np.uint8, count=count * self.record_size).reshape(count, -1)
        if not np.array_equal(raw[:, self.mask], np.broadcast_to(self.constant, (count, len(self.constant)))):
            return None
        packed = raw.view(self.dtype)[:, 0]
        return [packed[name].copy() for name in self.columns]  # contiguous, free of the chunk's bytes

    def decode(self, payloads: list[bytes]) -> list[np.ndarray]:
        parse, columns = self.message_class.FromString, self.columns
        rows = [[getattr(message, name) for name in columns] for message in map(parse, payloads)]
        return list(np.array(rows, dtype=float).reshape(len(payloads), len(columns)).T.copy())


def load_all(paths) -> list[Recording]:
    """Read every recording among ``paths`` (files, or folders searched for ``*.mcap``)."""
    return [load(path) for path in recording_paths(paths)]


class load_each:  # noqa: N801 (used as a function)
    """The recordings among ``paths``, as ``load_all`` finds them, each read only when the
    iteration reaches it: ``analyze.write_report(analyze.load_each(["recordings/"]), "report/")``
    holds one run in memory at a time. It has a ``len`` (for progress bars).

    ``unreadable``: a dict to skip the files that cannot be read instead of raising, each put
    there (path -> the ``RecordingError``'s one line) as it is met; a second pass (replay
    reads the runs twice) and ``len`` then leave it out. ``most``: read each as ``load(path,
    most=most)`` does (a long run's preview)."""

    def __init__(self, paths, unreadable: dict[Path, str] | None = None, most: int | None = None):
        self.paths = recording_paths(paths)
        self.unreadable, self.most = unreadable, most  # most: as for ``load``

    def __len__(self) -> int:
        return len(self.paths)

    def __iter__(self):
        for path in list(self.paths):
            try:
                recording = load(path) if self.most is None else load(path, most=self.most)
            except RecordingError as error:
                if self.unreadable is None:
                    raise
                self.unreadable[path] = str(error)
                self.paths.remove(path)
                continue
            yield recording
            del recording  # before the next file is read


def recording_paths(paths) -> list[Path]:
    """The recordings among ``paths``: one path (a string or a ``Path``) or several."""
    if isinstance(paths, (str, os.PathLike)):  # one path, not the characters of its name
        paths = [paths]
    found = []
    for path in map(Path, paths):
        if path.is_dir():
            found.extend(sorted(path.rglob("*.mcap")))
        elif path.exists():
            found.append(path)
        else:
            raise RecordingError(f"{path}: {_why_missing(path)}")
    unique: dict[Path, Path] = {}  # a file given twice (a folder twice, or a folder and a file in it): read once
    for path in found:
        unique.setdefault(path.resolve(), path)
    return list(unique.values())


def _why_missing(path: Path) -> str:
    """Why ``path`` cannot be found: "no such file or folder", or what stat says (a symlink loop...)."""
    try:
        path.stat()
    except OSError as error:
        if error.strerror and not isinstance(error, FileNotFoundError):
            return error.strerror
    return "no such file or folder"


def _data(content: bytes) -> ReadDataStream:
    return ReadDataStream(BytesIO(content))


def _name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower().replace("_", " ")
    except ValueError:
        return f"unknown (opcode {opcode:#x})"


def _summary_counts(stream, size: int) -> tuple[bool, dict[int, int]]:
    """Whether the file ends with a footer whose summary matches its CRC (an intact
    summary), and the messages per channel its statistics give; else (False, {}): the
    main pass says what is wrong."""
    footer = 1 + 8 + 20
    if size < 2 * len(MAGIC) + footer:
        return False, {}
    stream.seek(size - len(MAGIC) - footer)
    tail = stream.read(len(MAGIC) + footer)
    if tail[-len(MAGIC):] != MAGIC or tail[0] != Opcode.FOOTER:
        return False, {}
    summary_start, _, crc = struct.unpack_from("<QQI", tail, 9)
    if not len(MAGIC) < summary_start < size - len(tail):
        return False, {}
    stream.seek(summary_start)
    summary = stream.read(size - len(tail) - summary_start)
    if crc and zlib.crc32(tail[:25], zlib.crc32(summary)) != crc:
        return False, {}
    intact = bool(crc)  # a summary written without a CRC (allowed) vouches for nothing
    position = 0
    while position + 9 <= len(summary):
        opcode, length = struct.unpack_from("<BQ", summary, position)
        if opcode == Opcode.STATISTICS:
            try:
                return intact, dict(Statistics.read(_data(summary[position + 9:position + 9 + length]))
                                    .channel_message_counts)
            except Exception:  # garbled: the main pass finds it too
                return intact, {}
        position += 9 + length
    return intact, {}


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    """A chunk's records: never more than its declared ``size`` nor ``inflation_limit``."""
    if size > MAX_CHUNK:
        raise _Bad(f"corrupted: a chunk claims {size} bytes")
    if compression == "":
        return data
    if size > inflation_limit(len(data)):
        raise _Bad(f"corrupted: a chunk of {len(data)} bytes claims {size} uncompressed, more than "
                   f"{MAX_INFLATION} times as many (a decompression bomb)")
    if compression == "zstd":
        if zstandard.frame_content_size(data) not in (size, -1):
            raise _Bad("corrupted: a chunk's zstd frame does not match its size")
        try:
            return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        except zstandard.ZstdError as error:
            raise _Bad(f"corrupted: a chunk does not decompress: {error}") from None
    if compression == "lz4":
        import lz4.frame  # optional, as for the mcap package: only files written with lz4 need it

        try:  # one byte past the declared size tells a frame that inflates further
            return lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size + 1)
        except RuntimeError as error:
            raise _Bad(f"corrupted: a chunk does not decompress: {error}") from None
    raise _Bad(f"unsupported chunk compression {compression!r}")


def _decompress_partial(compression: str, data: bytes, size: int) -> bytes:
    """What the first bytes of a compressed chunk decompress to, at most ``size`` bytes
    and ``inflation_limit``, read a block at a time."""
    if compression == "":
        return data
    if compression != "zstd":
        return b""
    most, parts, total = min(size, inflation_limit(len(data))), [], 0
    reader = zstandard.ZstdDecompressor().stream_reader(data)
    try:
        while total < most:
            part = reader.read(min(2**20, most - total))
            if not part:
                break
            parts.append(part)
            total += len(part)
    except zstandard.ZstdError:  # where the cut frame stops making sense
        pass
    return b"".join(parts)


def _numbers(metadata: dict[str, str], prefix: str, fail) -> dict[str, float]:
    return {key[len(prefix):]: _number(key, value, fail) for key, value in metadata.items() if key.startswith(prefix)}


def _number(key: str, value: str, fail) -> float:
    """A metadata entry that must be a number; ``fail(message)`` names the entry if it is not."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return fail(f"metadata entry {key!r} is not a number: {value!r}")
