"""MCAP -> runs: a tidy pandas DataFrame per recording, plus its run metadata.

This reads any MCAP file with a protobuf topic ``/<model>/state`` of double fields and a
metadata record ``run``, whichever tool wrote it: ``analyze`` never imports ``simulate``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
from google.protobuf import descriptor_pb2, descriptor_pool
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

STATE_TOPIC_SUFFIX = "/state"
RUN_METADATA = "run"


class RecordingError(ValueError):
    """A file that is not a readable driftlab recording; the message names the file."""


@dataclass
class Recording:
    path: Path
    model: str
    data: pd.DataFrame  # one row per sample; columns as the schema names them ("t", "x", ...)
    metadata: dict[str, str]  # the ``run`` record, as written
    parameters: dict[str, float] = field(default_factory=dict)
    stats: dict[str, float] = field(default_factory=dict)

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


def load(path: str | Path) -> Recording:
    """Read one recording."""
    path = Path(path)
    try:
        with open(path, "rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            summary = reader.get_summary()
            channels = [ch for ch in (summary.channels.values() if summary else [])
                        if ch.topic.endswith(STATE_TOPIC_SUFFIX) and ch.message_encoding == "protobuf"]
            if len(channels) != 1:
                found = [ch.topic for ch in channels] or "none"
                raise RecordingError(f"{path}: no single '/<model>/state' protobuf topic (found {found})")
            topics = [channels[0].topic]
            columns = _field_names(summary.schemas[channels[0].schema_id])
            metadata = {}
            for record in reader.iter_metadata():
                if record.name == RUN_METADATA:
                    metadata = dict(record.metadata)
            rows = [[getattr(message, name) for name in columns]
                    for _, _, _, message in reader.iter_decoded_messages(topics=topics, log_time_order=False)]
    except RecordingError:
        raise
    except OSError as error:
        raise RecordingError(f"{path}: cannot read: {error.strerror}") from None
    except Exception as error:  # the file's bytes are not ours to trust: whatever they do, say which file
        raise RecordingError(f"{path}: not a readable MCAP recording ({type(error).__name__}: {error})") from None
    data = pd.DataFrame(rows, columns=columns, dtype=float)
    model = topics[0][1:-len(STATE_TOPIC_SUFFIX)]
    return Recording(path=path, model=model, data=data, metadata=metadata,
                     parameters=_numbers(metadata, "parameter."), stats=_numbers(metadata, "stats."))


def load_all(paths) -> list[Recording]:
    """Read every recording among ``paths`` (files, or folders searched for ``*.mcap``)."""
    return [load(path) for path in recording_paths(paths)]


def recording_paths(paths) -> list[Path]:
    found = []
    for path in map(Path, paths):
        if path.is_dir():
            found.extend(sorted(path.rglob("*.mcap")))
        elif path.exists():
            found.append(path)
        else:
            raise RecordingError(f"{path}: no such file or folder")
    return found


def _field_names(schema) -> list[str]:
    """The message's field names, from the schema's FileDescriptorSet (so that a recording
    with no samples, a run that failed at once, still has its columns)."""
    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(file)
    return [f.name for f in pool.FindMessageTypeByName(schema.name).fields]


def _numbers(metadata: dict[str, str], prefix: str) -> dict[str, float]:
    return {key[len(prefix):]: float(value) for key, value in metadata.items() if key.startswith(prefix)}
