"""MCAP throughput: driftlab's writer and reader against the plain ``mcap`` package, timed
side by side on the same samples in one run.

- write: ``McapRecorder.write`` of blocks of rows (encoding included) + ``finish``, against
  the ``mcap`` Writer given the payloads already encoded (its best case: only
  ``add_message`` and ``finish`` are timed);
- read: ``analyze.load`` to a DataFrame, against the ``mcap`` reader with every message
  decoded by protobuf into rows, on the same file; both results are checked to agree bit
  for bit first;
- write with ``--scene`` (``simulate/scene.py``: foxglove.SceneUpdate messages, at most 30 per
  simulated second), against the same write without it: what the scene costs.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

import analyze
from simulate import Run, simulate
from simulate.models import MODELS
from simulate.recording import McapRecorder, PayloadEncoder, message_class, topic
from simulate.run import FLUSH_ROWS

DT = 1e-4


def sample_rows(count: int) -> tuple[tuple[str, ...], np.ndarray]:
    """``count`` pendulum samples on a 1e-4 s grid: a simulated stretch, repeated, so that
    the values compress as real ones do (a shorter simulation keeps the setup quick)."""
    trajectory = simulate(Run(model="pendulum", duration=2.0, sample_dt=DT))
    rows = np.resize(trajectory.rows, (count, trajectory.rows.shape[1]))
    rows[:, 0] = np.arange(count) * DT
    return trajectory.fields, rows


def write_driftlab(path: Path, fields, rows: np.ndarray, scene: bool = False) -> float:
    started = time.perf_counter()
    recorder = McapRecorder(path, "pendulum", fields, scene=_scene(fields, rows) if scene else None)
    for start in range(0, len(rows), FLUSH_ROWS):
        recorder.write(rows[start:start + FLUSH_ROWS])
    recorder.finish({"model": "pendulum", "status": "ok"})
    return time.perf_counter() - started


def _scene(fields, rows: np.ndarray):
    from simulate.scene import SceneStream

    model = MODELS["pendulum"]
    parameters = {prm.name: prm.default for prm in model.parameters}
    return SceneStream(model.name, model.description, fields, parameters, float(rows[-1, 0]))


def write_plain_mcap(path: Path, fields, rows: np.ndarray) -> float:
    encoder = PayloadEncoder(len(fields))
    encoded = encoder.encode(rows)
    size = encoder.size
    payloads = [encoded[i * size:(i + 1) * size] for i in range(len(rows))]
    log_times = np.rint(rows[:, 0] * 1e9).astype(np.int64).tolist()
    with open(path, "wb") as stream:
        started = time.perf_counter()
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile="", library="baseline")
        schema_id = register_schema(writer, message_class("pendulum", fields))
        channel = writer.register_channel(topic("pendulum"), "protobuf", schema_id)
        add = writer.add_message
        for sequence, (log_time, payload) in enumerate(zip(log_times, payloads)):
            add(channel, log_time, payload, log_time, sequence)
        writer.finish()
        return time.perf_counter() - started


def read_plain_mcap(path: Path) -> np.ndarray:
    """Every message decoded with protobuf from the file's own FileDescriptorSet."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        (schema,) = reader.get_summary().schemas.values()
        pool = descriptor_pool.DescriptorPool()
        for file in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
            pool.Add(file)
        cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
        names = [f.name for f in cls.DESCRIPTOR.fields]
        parse = cls.FromString
        rows = [[getattr(message, name) for name in names]
                for message in (parse(m.data) for _, _, m in reader.iter_messages(log_time_order=False))]
    return np.array(rows)


def _best(fn, repeat: int) -> float:
    return min(fn() for _ in range(repeat))


def _timed(fn) -> float:
    started = time.perf_counter()
    fn()
    return time.perf_counter() - started


def run(quick: bool = False) -> list[dict]:
    count, repeat = (100_000, 1) if quick else (1_000_000, 3)
    fields, rows = sample_rows(count)
    with tempfile.TemporaryDirectory() as folder:
        ours_path, theirs_path = Path(folder) / "driftlab.mcap", Path(folder) / "plain.mcap"
        ours = _best(lambda: write_driftlab(ours_path, fields, rows), repeat)
        theirs = _best(lambda: write_plain_mcap(theirs_path, fields, rows), repeat)
        loaded = analyze.load(ours_path).data.to_numpy()
        plain = read_plain_mcap(ours_path)
        if not (loaded.tobytes() == plain.tobytes() == rows.tobytes()):
            raise AssertionError("the readers disagree with each other or with the samples written")
        del loaded, plain
        read_ours = _best(lambda: _timed(lambda: analyze.load(ours_path)), repeat)
        read_theirs = _best(lambda: _timed(lambda: read_plain_mcap(ours_path)), repeat)
        with_scene = _best(lambda: write_driftlab(ours_path, fields, rows, scene=True), repeat)
    return [
        {"benchmark": "MCAP write, pendulum samples", "driftlab": count / ours, "baseline": count / theirs,
         "unit": "/s", "ratio": theirs / ours,
         "against": "mcap Writer.add_message with payloads prebuilt (samples/s, higher is better)"},
        {"benchmark": "MCAP read to a DataFrame", "driftlab": count / read_ours, "baseline": count / read_theirs,
         "unit": "/s", "ratio": read_theirs / read_ours,
         "against": "mcap reader + protobuf decoding of every message (samples/s, higher is better)"},
        {"benchmark": "MCAP write with --scene", "driftlab": count / with_scene, "baseline": count / ours,
         "unit": "/s", "ratio": ours / with_scene,
         "against": f"the same write without the scene ({count * DT:g} simulated s: samples/s, higher is better)"},
    ]


if __name__ == "__main__":
    import sys

    for row in run(quick="--quick" in sys.argv):
        print(row)
