"""A run's samples and description -> one MCAP file.

Each sample is one protobuf message on ``/<model>/state`` whose fields are the model's
columns (``Model.fields``), all doubles. The schema is a FileDescriptorSet built from those
names, so any MCAP tool decodes fields rather than bytes. The payloads are encoded with
numpy, a whole block at a time: a message of doubles is a fixed layout of field tags and
little-endian floats (every field written, zeros too, which is valid protobuf and keeps
each message the same size). ``log_time`` is the simulation time in ns, and nothing else in
the file depends on the clock, so the same run gives the same bytes.

The file is written under a temporary name beside the target and renamed when complete:
the output path holds either the previous file or a finished recording, never a torso.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

from simulate.errors import UsageError

SCHEMA_PACKAGE = "driftlab"
RUN_METADATA = "run"


def topic(model_name: str) -> str:
    return f"/{model_name}/state"


def message_class(model_name: str, fields: tuple[str, ...]):
    """A protobuf message class with one double field per column, numbered from 1."""
    file = descriptor_pb2.FileDescriptorProto(
        name=f"{SCHEMA_PACKAGE}/{model_name}.proto", package=SCHEMA_PACKAGE, syntax="proto3")
    message = file.message_type.add(name=f"{model_name.capitalize()}State")
    for number, name in enumerate(fields, start=1):
        message.field.add(name=name, number=number, type=descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE,
                          label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(f"{SCHEMA_PACKAGE}.{message.name}"))


class PayloadEncoder:
    """Encodes rows of doubles as protobuf messages with every field present."""

    def __init__(self, field_count: int):
        tags = [_varint((number << 3) | 1) for number in range(1, field_count + 1)]  # wire type 1: 64-bit
        offsets, position = [], 0
        for tag in tags:
            offsets.append(position + len(tag))
            position += len(tag) + 8
        self.size = position
        self.dtype = np.dtype({"names": [f"f{i}" for i in range(field_count)], "formats": ["<f8"] * field_count,
                               "offsets": offsets, "itemsize": position})
        self._template = np.zeros(position, dtype=np.uint8)
        for tag, offset in zip(tags, offsets):
            self._template[offset - len(tag):offset] = np.frombuffer(tag, dtype=np.uint8)
        self._tag_bytes = self._template != 0

    def encode(self, rows: np.ndarray) -> bytes:
        """All rows' payloads, concatenated: message i is ``[i * size, (i + 1) * size)``."""
        packed = np.zeros(len(rows), dtype=self.dtype)
        raw = packed.view(np.uint8).reshape(len(rows), self.size)
        raw[:, self._tag_bytes] = self._template[self._tag_bytes]
        for i, name in enumerate(self.dtype.names):
            packed[name] = rows[:, i]
        return packed.tobytes()


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def temporary_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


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


class McapRecorder:
    """Streams sample blocks into a temporary MCAP file; ``finish`` completes and renames it."""

    def __init__(self, path: Path, model_name: str, fields: tuple[str, ...]):
        self.path = Path(path)
        self._temporary = temporary_path(self.path)
        try:
            self._stream = open(self._temporary, "wb")
        except OSError as error:
            raise UsageError(f"cannot write {str(self.path)!r}: {error.strerror}") from None
        self._writer = Writer(self._stream, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="driftlab")
        schema_id = register_schema(self._writer, message_class(model_name, fields))
        self._channel = self._writer.register_channel(topic(model_name), "protobuf", schema_id)
        self._encoder = PayloadEncoder(len(fields))
        self._sequence = 0

    def write(self, rows: np.ndarray) -> None:
        size = self._encoder.size
        payloads = self._encoder.encode(rows)
        log_times = np.rint(rows[:, 0] * 1e9).astype(np.int64).tolist()
        add = self._writer.add_message
        for i, log_time in enumerate(log_times):
            add(self._channel, log_time, payloads[i * size:(i + 1) * size], log_time, self._sequence + i)
        self._sequence += len(rows)

    def finish(self, metadata: dict[str, str]) -> None:
        self._writer.add_metadata(RUN_METADATA, metadata)
        self._writer.finish()
        self._stream.close()
        os.replace(self._temporary, self.path)

    def abort(self) -> None:
        self._stream.close()
        self._temporary.unlink(missing_ok=True)
